//! `allday train`, and the configuration a checkpoint was trained with (for the commands
//! that load one).

use crate::progress::TrainBar;
use allday::config::{Config, PRESETS};
use std::cell::RefCell;
use std::path::{Path, PathBuf};
use std::sync::atomic::AtomicBool;

#[derive(clap::Args)]
pub struct TrainArgs {
    /// TOML configuration (every key: README.md); default: the preset alone.
    #[arg(long)]
    config: Option<PathBuf>,
    /// Preset when no file is given.
    #[arg(long, default_value = "full", value_parser = clap::builder::PossibleValuesParser::new(PRESETS))]
    preset: String,
    /// Overrides `data.path`.
    #[arg(long)]
    data: Option<PathBuf>,
    /// Overrides `run.dir`.
    #[arg(long)]
    dir: Option<PathBuf>,
    /// Overrides `run.max_steps`.
    #[arg(long)]
    max_steps: Option<usize>,
    /// Overrides `run.max_minutes`.
    #[arg(long)]
    minutes: Option<f64>,
    /// Continue from the newest checkpoint in the run folder.
    #[arg(long)]
    resume: bool,
    /// Override any configuration key, after the file and the flags above (repeatable):
    /// `--set optim.learning_rate=3e-4 --set model.init=runs/a/checkpoints/best`.
    #[arg(long = "set", value_name = "KEY=VALUE")]
    set: Vec<String>,
    #[command(flatten)]
    pub device: crate::DeviceArg,
}

impl TrainArgs {
    /// The configuration: file or preset, then the flags, then `--set`.
    fn config(&self) -> anyhow::Result<Config> {
        let mut c = match &self.config {
            Some(path) => Config::from_file(path)?,
            None => Config::preset(&self.preset)?,
        };
        if let Some(d) = &self.data {
            c.data.path = d.clone();
        }
        if let Some(d) = &self.dir {
            c.run.dir = d.clone();
        }
        c.run.max_steps = self.max_steps.unwrap_or(c.run.max_steps);
        c.run.max_minutes = self.minutes.unwrap_or(c.run.max_minutes);
        c.validate().map_err(|(key, reason)| anyhow::anyhow!("`{key}`: {reason}"))?;
        Ok(c.with_overrides(&self.set)?)
    }
}

pub fn run(args: TrainArgs, stop: &AtomicBool) -> anyhow::Result<()> {
    let mut c = args.config()?;
    c.run.device = args.device.device.unwrap_or(c.run.device);
    let device = &c.run.device.open()?;
    let bar = RefCell::new(TrainBar::new());
    let summary = allday::session::train_session(
        &c,
        args.resume,
        stop,
        device,
        |p| bar.borrow_mut().prepare(&p),
        |e| bar.borrow_mut().on(&e),
    )?;
    bar.borrow().bar.finish_and_clear();
    eprintln!(
        "{:?} after {} steps ({:.1} min, {} skipped); last checkpoint {}; log {}",
        summary.stop,
        summary.steps,
        summary.elapsed_s / 60.0,
        summary.skipped_steps,
        summary.last_checkpoint.map_or("none".into(), |p| p.display().to_string()),
        c.run.dir.join("log.jsonl").display()
    );
    Ok(())
}

/// The configuration stored with a checkpoint.
pub fn checkpoint_config(checkpoint: &Path) -> anyhow::Result<Config> {
    let state = allday::checkpoint::read_state(checkpoint)?;
    Ok(Config::from_toml(&state.config, Some(&checkpoint.join("state.json")))?)
}
