//! `allday quickstart`.

use crate::progress::{TrainBar, bar};
use allday::workflow::quickstart::{QuickstartEvent, QuickstartOptions, quickstart};
use candle_core::Device;
use indicatif::ProgressBar;
use std::path::PathBuf;
use std::sync::atomic::AtomicBool;

#[derive(clap::Args)]
pub struct QuickstartArgs {
    /// Wall-clock budget of this invocation in minutes (everything included).
    #[arg(long, default_value_t = 10.0)]
    minutes: f64,
    /// Output folder.
    #[arg(long, default_value = "runs/quickstart")]
    dir: PathBuf,
    /// Frames rendered per condition.
    #[arg(long, default_value_t = 300)]
    frames: usize,
    /// Render the street at this multiple of the training size (per axis, 1-4) and let the
    /// trainer downsample, as a real camera's frames are (2: the night 9 dB cleaner at the
    /// training size; docs/results.md §12).
    #[arg(long, default_value_t = 1)]
    capture_scale: usize,
    #[command(flatten)]
    pub device: crate::DeviceArg,
}

pub fn run(args: QuickstartArgs, stop: &AtomicBool, device: &Device) -> anyhow::Result<()> {
    let QuickstartArgs { minutes, dir, frames, capture_scale, .. } = args;
    let options = QuickstartOptions { dir, minutes, frames, capture_scale, ..Default::default() };
    let mut train_bar = TrainBar::new();
    let mut render_bar = ProgressBar::hidden();
    let report = quickstart(&options, stop, device, |event| match event {
        QuickstartEvent::Phase(what) => eprintln!("== {what}"),
        QuickstartEvent::Rendered(done, total) => {
            if done == 1 {
                render_bar = bar(total as u64, "rendering");
            }
            render_bar.set_position(done as u64);
        }
        QuickstartEvent::Preparing(p) => train_bar.prepare(p),
        QuickstartEvent::Training(e) => train_bar.on(e),
        QuickstartEvent::Progress(row) => train_bar.bar.println(format!(
            "after {} steps ({:.1} min): night Abs Rel {}",
            row.steps,
            row.minutes,
            row.night_abs_rel.map_or("–".into(), |a| format!("{a:.3}"))
        )),
    })?;
    train_bar.bar.finish_and_clear();
    eprintln!("report: {}", report.display());
    Ok(())
}
