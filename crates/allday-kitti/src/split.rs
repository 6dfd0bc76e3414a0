//! Monodepth2's split lists (`splits/eigen_zhou/train_files.txt`,
//! `splits/eigen/test_files.txt`, ...): one frame per line, `<date>/<drive> <frame> <l|r>`.
//! The lists are read from the user's copy: allday ships none.

use crate::calib::Camera;
use crate::error::{KittiError, Result};
use std::path::Path;

/// One line of a split list.
#[derive(Clone, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct SplitEntry {
    /// The drive folder under the raw root, e.g. `2011_09_26/2011_09_26_drive_0002_sync`.
    pub folder: String,
    /// The frame number (the file name without its zero padding).
    pub frame: u32,
    /// The camera: `l` is `image_02`, `r` is `image_03`.
    pub camera: Camera,
}

impl SplitEntry {
    /// The date folder holding the drive's calibration files (the folder's first part).
    pub fn date(&self) -> &str {
        self.folder.split('/').next().unwrap_or(&self.folder)
    }

    /// The line of a split list that this entry is.
    pub fn to_line(&self) -> String {
        let side = match self.camera {
            Camera::Left => "l",
            Camera::Right => "r",
        };
        format!("{} {:010} {side}", self.folder, self.frame)
    }
}

/// Reads a split list.
pub fn read_split(path: &Path) -> Result<Vec<SplitEntry>> {
    let text = std::fs::read_to_string(path).map_err(|e| KittiError::io(path, e))?;
    parse_split(&text, path)
}

/// Parses a split list; `path` names it in errors (with the line).
pub fn parse_split(text: &str, path: &Path) -> Result<Vec<SplitEntry>> {
    let mut entries = Vec::new();
    for (i, line) in text.lines().enumerate() {
        let fields: Vec<&str> = line.split_whitespace().collect();
        if fields.is_empty() {
            continue;
        }
        let bad = |reason: String| KittiError::format(path, Some(i + 1), reason);
        let [folder, frame, side] = fields[..] else {
            return Err(bad(format!("expected `<date>/<drive> <frame> <l|r>`, got {} fields", fields.len())));
        };
        let frame = frame.parse::<u32>().map_err(|e| bad(format!("frame `{frame}`: {e}")))?;
        let camera = match side {
            "l" => Camera::Left,
            "r" => Camera::Right,
            other => return Err(bad(format!("side `{other}` is neither `l` nor `r`"))),
        };
        if folder.split('/').filter(|p| !p.is_empty()).count() != 2 || folder.contains("..") {
            return Err(bad(format!("folder `{folder}` is not `<date>/<drive>`")));
        }
        entries.push(SplitEntry { folder: folder.to_string(), frame, camera });
    }
    if entries.is_empty() {
        return Err(KittiError::format(path, None, "the split list is empty"));
    }
    Ok(entries)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn monodepth2_lines_parse_padded_or_not() {
        let text =
            "2011_09_26/2011_09_26_drive_0002_sync 0000000069 l\n\n2011_09_30/2011_09_30_drive_0028_sync 473 r\n";
        let e = parse_split(text, Path::new("test_files.txt")).unwrap();
        assert_eq!(e.len(), 2);
        assert_eq!((e[0].frame, e[0].camera, e[0].date()), (69, Camera::Left, "2011_09_26"));
        assert_eq!((e[1].frame, e[1].camera), (473, Camera::Right));
        assert_eq!(e[0].to_line(), "2011_09_26/2011_09_26_drive_0002_sync 0000000069 l");
    }

    #[test]
    fn bad_lines_name_the_file_and_line() {
        for (text, what) in [
            ("a/b 5\n", "2 fields"),
            ("a/b x l\n", "frame `x`"),
            ("a/b 5 c\n", "side `c`"),
            ("a 5 l\n", "not `<date>/<drive>`"),
            ("../b 5 l\n", "not `<date>/<drive>`"),
        ] {
            let e = parse_split(&format!("a/b 1 l\n{text}"), Path::new("s.txt")).unwrap_err().to_string();
            assert!(e.contains("s.txt:2") && e.contains(what), "{e}");
        }
        assert!(parse_split("\n", Path::new("s.txt")).unwrap_err().to_string().contains("empty"));
    }
}
