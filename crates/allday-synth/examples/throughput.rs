//! Frames per second of a whole sequence with all ground truth (in memory, no disk).
//!
//! `cargo run --release -p allday-synth --example throughput -- <condition> <width> <height> <frames> [blur]`

use allday_synth::config::BlurConfig;
use allday_synth::{Sequence, SynthConfig};
use std::time::Instant;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().collect();
    let condition = args.get(1).map_or("night", String::as_str).parse()?;
    let width = args.get(2).map_or(Ok(192), |s| s.parse())?;
    let height = args.get(3).map_or(Ok(96), |s| s.parse())?;
    let frames = args.get(4).map_or(Ok(1000), |s| s.parse())?;
    let blur = args.get(5).is_some_and(|s| s == "blur");
    let config = SynthConfig {
        condition,
        width,
        height,
        frames,
        motion_blur: BlurConfig { enabled: blur, ..Default::default() },
        ..Default::default()
    };
    let start = Instant::now();
    let sequence = Sequence::new(&config)?;
    let built = start.elapsed().as_secs_f64();
    let mut checksum = 0.0f64;
    for frame in sequence.frames() {
        checksum += frame.depth.data.iter().map(|&d| d as f64).sum::<f64>();
    }
    let total = start.elapsed().as_secs_f64();
    println!(
        "{condition} {width}x{height} {frames} frames blur={blur}: {total:.2} s ({:.1} fps; world built in {built:.2} s; checksum {checksum:.3e})",
        frames as f64 / total
    );
    Ok(())
}
