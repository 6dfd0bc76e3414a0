//! Times each preparation stage on one image of the bench recording (made by
//! `cargo bench --bench robotcar_prepare`): a profiling aid.
use allday::robotcar::Lut;
use allday::robotcar::demosaic::{BayerPattern, Demosaic, demosaic};
use allday::robotcar::image::{BayerImage, resize_area};
use std::path::Path;
use std::time::Instant;

fn main() {
    // SAFETY: first thing in the process, before any thread exists.
    #[allow(unsafe_code)]
    unsafe {
        allday::threads::configure_cpu_process()
    };
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("target/robotcar-bench");
    let (lut, _) = Lut::read(&dir.join("synthetic_distortion_lut.bin"), "synthetic", 1280, 960).unwrap();
    let first = std::fs::read_dir(dir.join("traversal/stereo/left")).unwrap().next().unwrap().unwrap().path();
    for _ in 0..3 {
        let t = Instant::now();
        let raw = BayerImage::read_png(&first).unwrap();
        let t1 = t.elapsed();
        let rgb = demosaic(&raw, BayerPattern::Gbrg, Demosaic::EdgeAware).unwrap();
        let t2 = t.elapsed();
        let bil = demosaic(&raw, BayerPattern::Gbrg, Demosaic::Bilinear).unwrap();
        let t3 = t.elapsed();
        let und = lut.undistort_rows(&rgb, 768).unwrap();
        let t4 = t.elapsed();
        let small = resize_area(&und, 640, 384).unwrap();
        let t5 = t.elapsed();
        let bytes = small.to_u8_saturating();
        let t6 = t.elapsed();
        let config = allday::robotcar::PrepareConfig::default();
        let fused = allday::robotcar::prepare::prepare_image(&raw, &lut, &config).unwrap();
        let t7 = t.elapsed();
        let composed = allday::robotcar::prepare::prepare_image_composed(&raw, &lut, &config).unwrap();
        let t8 = t.elapsed();
        println!("prepare_image (fused) {:?}, composed {:?} ({} {})", t7 - t6, t8 - t7, fused.len(), composed.len());
        println!(
            "decode {:?} edge-aware {:?} bilinear {:?} undistort {:?} resize {:?} cast {:?} ({} {})",
            t1,
            t2 - t1,
            t3 - t2,
            t4 - t3,
            t5 - t4,
            t6 - t5,
            bil.data.len(),
            bytes.len()
        );
    }
}
