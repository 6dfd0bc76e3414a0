//! Velodyne scans: `velodyne_points/data/<frame>.bin`, float32 little-endian
//! (x forward, y left, z up, reflectance) per point.

use crate::error::{KittiError, Result};
use std::path::Path;

/// The points of one scan, `[x, y, z, reflectance]` in Velodyne coordinates (metres).
pub fn read_velodyne(path: &Path) -> Result<Vec<[f32; 4]>> {
    let bytes = std::fs::read(path).map_err(|e| KittiError::io(path, e))?;
    parse_velodyne(&bytes, path)
}

/// Parses the bytes of a scan; `path` names it in errors (a length that is not a whole
/// number of 16-byte points is a truncated or foreign file).
pub fn parse_velodyne(bytes: &[u8], path: &Path) -> Result<Vec<[f32; 4]>> {
    if !bytes.len().is_multiple_of(16) {
        return Err(KittiError::format(
            path,
            None,
            format!("{} bytes is not a whole number of 16-byte points (truncated?)", bytes.len()),
        ));
    }
    Ok(bytes
        .chunks_exact(16)
        .map(|p| {
            let f = |i: usize| f32::from_le_bytes([p[4 * i], p[4 * i + 1], p[4 * i + 2], p[4 * i + 3]]);
            [f(0), f(1), f(2), f(3)]
        })
        .collect())
}

/// The bytes of a scan (the inverse of [`parse_velodyne`]).
pub fn velodyne_bytes(points: &[[f32; 4]]) -> Vec<u8> {
    points.iter().flat_map(|p| p.iter().flat_map(|v| v.to_le_bytes())).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn points_round_trip_and_a_truncated_scan_is_an_error() {
        let pts = vec![[1.5f32, -2.0, 0.25, 0.5], [10.0, 0.0, -1.75, 0.0]];
        let bytes = velodyne_bytes(&pts);
        assert_eq!(bytes.len(), 32);
        assert_eq!(&bytes[..4], &1.5f32.to_le_bytes());
        assert_eq!(parse_velodyne(&bytes, Path::new("a.bin")).unwrap(), pts);
        let e = parse_velodyne(&bytes[..30], Path::new("d/0000000005.bin")).unwrap_err().to_string();
        assert!(e.contains("d/0000000005.bin") && e.contains("30 bytes"), "{e}");
    }
}
