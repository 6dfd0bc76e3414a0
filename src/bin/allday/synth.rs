//! `allday synth`.

use crate::progress::bar;
use allday::synth::{Condition, Sequence, SynthConfig, write::write_sequence};
use std::path::PathBuf;

#[derive(clap::Args)]
pub struct SynthArgs {
    /// Output folder (docs/data-formats.md).
    #[arg(long)]
    out: PathBuf,
    /// A TOML file of `allday_synth::SynthConfig` keys; flags below override it.
    #[arg(long)]
    config: Option<PathBuf>,
    /// day, dusk or night.
    #[arg(long)]
    condition: Option<Condition>,
    /// Street seed.
    #[arg(long)]
    seed: Option<u64>,
    /// Number of frames.
    #[arg(long)]
    frames: Option<usize>,
    /// Image width.
    #[arg(long)]
    width: Option<usize>,
    /// Image height.
    #[arg(long)]
    height: Option<usize>,
}

pub fn run(args: SynthArgs) -> anyhow::Result<()> {
    let mut c = match &args.config {
        Some(path) => SynthConfig::from_file(path)?,
        None => SynthConfig::default(),
    };
    c.condition = args.condition.unwrap_or(c.condition);
    c.seed = args.seed.unwrap_or(c.seed);
    c.frames = args.frames.unwrap_or(c.frames);
    c.width = args.width.unwrap_or(c.width);
    c.height = args.height.unwrap_or(c.height);
    let sequence = Sequence::new(&c)?;
    let progress = bar(c.frames as u64, "rendering");
    let written = write_sequence(&sequence, &args.out, |done, _| progress.set_position(done as u64))?;
    progress.finish();
    eprintln!(
        "wrote {} frames to {} ({} / {} / {} train / val / test triplets)",
        written.frames,
        args.out.display(),
        written.splits.train_stride_1.len(),
        written.splits.val.len(),
        written.splits.test.len()
    );
    Ok(())
}
