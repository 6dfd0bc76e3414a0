//! Renders a sequence to disk in the layout of `docs/data-formats.md` (until the trainer's
//! `allday synth` subcommand exists).
//!
//! `cargo run --release -p allday-synth --example write_sequence -- <out-dir> [config.toml]`
//! With no config file the defaults are used (320x192, 200 day frames, seed 1).

use allday_synth::SynthConfig;
use allday_synth::write::write_sequence;
use std::path::PathBuf;
use std::time::Instant;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let mut args = std::env::args().skip(1);
    let out = PathBuf::from(args.next().ok_or("usage: write_sequence <out-dir> [config.toml]")?);
    let config = match args.next() {
        Some(path) => SynthConfig::from_file(&PathBuf::from(path))?,
        None => SynthConfig::default(),
    };
    let sequence = allday_synth::Sequence::new(&config)?;
    let start = Instant::now();
    let written = write_sequence(&sequence, &out, |done, total| {
        if done % 50 == 0 || done == total {
            eprintln!("{done}/{total} frames ({:.1} s)", start.elapsed().as_secs_f64());
        }
    })?;
    eprintln!(
        "wrote {} frames to {} (train {} / val {} / test {} triplets at stride 1)",
        written.frames,
        written.dir.display(),
        written.splits.train_stride_1.len(),
        written.splits.val.len(),
        written.splits.test.len()
    );
    Ok(())
}
