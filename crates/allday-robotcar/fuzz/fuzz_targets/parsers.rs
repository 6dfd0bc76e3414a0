//! One target for every parser of the crate, and for demosaicing and preparation of
//! mosaics of any size: the first byte picks which, the rest is the input. Errors are
//! fine; panics are not.
#![no_main]

use allday_robotcar::calibration::{CameraModel, parse_extrinsics};
use allday_robotcar::demosaic::{BayerPattern, Demosaic, demosaic};
use allday_robotcar::prepare::{PrepareConfig, prepare_image};
use allday_robotcar::image::BayerImage;
use allday_robotcar::lidar::LmsScan;
use allday_robotcar::poses::{InsLog, VisualOdometry, parse_gps};
use allday_robotcar::splits::parse_triplets;
use allday_robotcar::text::parse_timestamps;
use allday_robotcar::undistort::Lut;
use libfuzzer_sys::fuzz_target;
use std::path::Path;

fuzz_target!(|data: &[u8]| {
    let Some((&which, rest)) = data.split_first() else { return };
    let path = Path::new("fuzz");
    let text = String::from_utf8_lossy(rest);
    match which % 11 {
        0 => drop(parse_timestamps(&text, path)),
        1 => {
            if let Ok(vo) = VisualOdometry::parse(&text, path) {
                let _ = vo.gaps();
                let t = vo.rows[0].source;
                let _ = vo.relative_poses(&[t, t + 1], t, allday_robotcar::PoseMode::SdkCompat);
                let _ = vo.relative_poses(&[t, t + 1], t, allday_robotcar::PoseMode::Corrected);
            }
        }
        2 => {
            if let Ok(ins) = InsLog::parse_ins(&text, path) {
                let t = ins.samples[0].timestamp;
                let _ = ins.relative_poses(&[t], t, allday_robotcar::PoseMode::SdkCompat);
            }
        }
        3 => drop(InsLog::parse_rtk(&text, path)),
        4 => drop(parse_gps(&text, path)),
        5 => drop(LmsScan::from_bytes(rest, path)),
        6 => drop(CameraModel::parse("fuzz", &text, path)),
        7 => drop(parse_extrinsics(&text, path)),
        8 => {
            // A LUT for a small image whose size comes from the first byte.
            let side = 2 + (rest.first().copied().unwrap_or(0) as usize % 6);
            drop(Lut::from_bytes(rest.get(1..).unwrap_or(&[]), side, side, path));
        }
        9 => {
            drop(parse_triplets(&text, path));
            drop(BayerImage::decode_png(rest, path));
        }
        _ => {
            // A mosaic of any small size, demosaiced both ways and prepared through a LUT.
            let Some((&w, pixels)) = rest.split_first() else { return };
            let w = 1 + w as usize % 40;
            let h = pixels.len() / w;
            let raw = BayerImage { width: w, height: h, data: pixels[..w * h].to_vec() };
            for method in [Demosaic::Bilinear, Demosaic::EdgeAware] {
                for pattern in [BayerPattern::Gbrg, BayerPattern::Rggb] {
                    drop(demosaic(&raw, pattern, method));
                }
                if let Ok(lut) = Lut::identity(w, h) {
                    let config = PrepareConfig { width: 1 + w / 2, height: 1 + h / 3, demosaic: method, ..Default::default() };
                    drop(prepare_image(&raw, &lut, &config));
                }
            }
        }
    }
});
