//! `allday ablate`.

use crate::progress::TrainBar;
use allday::workflow::ablate::{AblateEvent, AblateOptions, ablate};
use anyhow::Context;
use candle_core::Device;
use std::path::PathBuf;
use std::sync::atomic::AtomicBool;

#[derive(clap::Args)]
pub struct AblateArgs {
    /// Optimiser steps per run.
    #[arg(long, default_value_t = 250)]
    steps: usize,
    /// Output folder.
    #[arg(long, default_value = "runs/ablate")]
    dir: PathBuf,
    /// Frames rendered per condition and street.
    #[arg(long, default_value_t = 400)]
    frames: usize,
    #[command(flatten)]
    pub device: crate::DeviceArg,
}

pub fn run(args: AblateArgs, stop: &AtomicBool, device: &Device) -> anyhow::Result<()> {
    let AblateArgs { steps, dir, frames, .. } = args;
    let options = AblateOptions { dir, steps, frames, ..Default::default() };
    let mut train_bar = TrainBar::new();
    let table = ablate(&options, stop, device, |event| match event {
        AblateEvent::Run(v, done) => eprintln!("== {}{}", v.label, if done { " (finished, skipped)" } else { "" }),
        AblateEvent::Preparing(p) => train_bar.prepare(p),
        AblateEvent::Training(e) => train_bar.on(e),
    })?;
    train_bar.bar.finish_and_clear();
    let text = std::fs::read_to_string(&table).with_context(|| format!("reading {}", table.display()))?;
    println!("{text}");
    eprintln!("table: {}", table.display());
    Ok(())
}
