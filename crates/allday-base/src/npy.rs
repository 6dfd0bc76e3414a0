//! `.npy` files of little-endian `f32` in C order: the on-disk format of depth maps, flow and
//! lighting ground truth (`numpy.load` reads them); `f64` files (numpy's default) are read too.

use crate::error::{BaseError, Result};
use std::io::{Read, Write};
use std::path::Path;

const MAGIC: &[u8] = b"\x93NUMPY";

fn format_error(path: &Path, reason: impl Into<String>) -> BaseError {
    BaseError::File { path: path.to_path_buf(), reason: reason.into() }
}

fn io_error(path: &Path, source: std::io::Error) -> BaseError {
    BaseError::Io { path: path.to_path_buf(), source }
}

/// Writes `data` with `shape` (C order) as a version 1.0 `.npy` file of `<f4`.
pub fn write_npy(path: &Path, shape: &[usize], data: &[f32]) -> Result<()> {
    let count: usize = shape.iter().product();
    if count != data.len() {
        return Err(BaseError::invalid("data", format!("{} values for shape {shape:?}", data.len())));
    }
    let dims = match shape {
        [d] => format!("({d},)"),
        _ => format!("({})", shape.iter().map(|d| d.to_string()).collect::<Vec<_>>().join(", ")),
    };
    let mut header = format!("{{'descr': '<f4', 'fortran_order': False, 'shape': {dims}, }}");
    // Magic (6) + version (2) + length (2) + header + '\n' is padded to a multiple of 64.
    let unpadded = MAGIC.len() + 4 + header.len() + 1;
    header.push_str(&" ".repeat(unpadded.next_multiple_of(64) - unpadded));
    header.push('\n');
    let mut bytes = Vec::with_capacity(MAGIC.len() + 4 + header.len() + 4 * data.len());
    bytes.extend_from_slice(MAGIC);
    bytes.extend_from_slice(&[1, 0]);
    bytes.extend_from_slice(&(header.len() as u16).to_le_bytes());
    bytes.extend_from_slice(header.as_bytes());
    for v in data {
        bytes.extend_from_slice(&v.to_le_bytes());
    }
    let mut file = std::fs::File::create(path).map_err(|e| io_error(path, e))?;
    file.write_all(&bytes).map_err(|e| io_error(path, e))
}

/// Reads a `.npy` file of `<f4` or `<f8` (numpy's default float64, narrowed to `f32`) in C
/// order, returning its shape and values.
pub fn read_npy(path: &Path) -> Result<(Vec<usize>, Vec<f32>)> {
    let mut bytes = Vec::new();
    std::fs::File::open(path).and_then(|mut f| f.read_to_end(&mut bytes)).map_err(|e| io_error(path, e))?;
    if bytes.len() < 10 || &bytes[..6] != MAGIC {
        return Err(format_error(path, "not a .npy file (bad magic)"));
    }
    let (header_len, start) = match bytes[6] {
        1 => (u16::from_le_bytes([bytes[8], bytes[9]]) as usize, 10),
        2 | 3 if bytes.len() >= 12 => (u32::from_le_bytes([bytes[8], bytes[9], bytes[10], bytes[11]]) as usize, 12),
        v => return Err(format_error(path, format!("unsupported .npy version {v}"))),
    };
    let header = bytes
        .get(start..start + header_len)
        .and_then(|h| std::str::from_utf8(h).ok())
        .ok_or_else(|| format_error(path, "truncated or non-UTF-8 header"))?;
    let field = |key: &str| -> Result<&str> {
        let at = header.find(key).ok_or_else(|| format_error(path, format!("header has no {key}")))?;
        Ok(header[at + key.len()..].trim_start_matches([':', ' ']))
    };
    let descr = field("'descr'")?;
    // numpy writes float64 by default: read it too, narrowed to f32.
    let width = if descr.starts_with("'<f4'") {
        4
    } else if descr.starts_with("'<f8'") {
        8
    } else {
        return Err(format_error(
            path,
            format!("dtype must be '<f4' or '<f8', header says {}", descr.split(',').next().unwrap_or("")),
        ));
    };
    if !field("'fortran_order'")?.starts_with("False") {
        return Err(format_error(path, "Fortran-order arrays are not supported"));
    }
    let shape_text = field("'shape'")?;
    let inner = shape_text
        .strip_prefix('(')
        .and_then(|s| s.split(')').next())
        .ok_or_else(|| format_error(path, "malformed shape"))?;
    let shape = inner
        .split(',')
        .map(str::trim)
        .filter(|s| !s.is_empty())
        .map(|s| s.parse::<usize>().map_err(|_| format_error(path, format!("bad dimension {s:?} in shape"))))
        .collect::<Result<Vec<_>>>()?;
    let count: usize = shape.iter().product();
    let payload = &bytes[start + header_len..];
    if payload.len() != width * count {
        return Err(format_error(
            path,
            format!("shape {shape:?} needs {} bytes of data, the file has {}", width * count, payload.len()),
        ));
    }
    let data = if width == 4 {
        payload.chunks_exact(4).map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]])).collect()
    } else {
        payload
            .chunks_exact(8)
            .map(|c| f64::from_le_bytes([c[0], c[1], c[2], c[3], c[4], c[5], c[6], c[7]]) as f32)
            .collect()
    };
    Ok((shape, data))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn round_trip_and_header_alignment() {
        let scratch = tempfile::Builder::new().prefix("allday-npy-").tempdir().unwrap();
        let dir = scratch.path().to_path_buf();
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("a.npy");
        let data: Vec<f32> = (0..24).map(|i| i as f32 * 0.5 - 3.0).collect();
        write_npy(&path, &[2, 3, 4], &data).unwrap();
        let bytes = std::fs::read(&path).unwrap();
        assert_eq!((bytes.len() - 4 * 24) % 64, 0);
        let (shape, back) = read_npy(&path).unwrap();
        assert_eq!(shape, vec![2, 3, 4]);
        assert_eq!(back, data);
        write_npy(&path, &[5], &data[..5]).unwrap();
        assert_eq!(read_npy(&path).unwrap().0, vec![5]);
        assert!(write_npy(&path, &[5, 5], &data).is_err());
        std::fs::write(&path, &bytes[..bytes.len() - 3]).unwrap();
        let err = read_npy(&path).unwrap_err().to_string();
        assert!(err.contains("a.npy") && err.contains("bytes"), "{err}");
        assert!(matches!(read_npy(&path), Err(BaseError::File { .. })), "a truncated file is malformed");
        match read_npy(&dir.join("missing.npy")) {
            Err(BaseError::Io { source, .. }) => assert_eq!(source.kind(), std::io::ErrorKind::NotFound),
            other => panic!("expected BaseError::Io, got {other:?}"),
        }
    }
}
