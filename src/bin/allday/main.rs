//! The `allday` command line: `quickstart`, `train`, `eval`, `predict`, `ablate`, `synth`, `average`,
//! `denoise train | apply`, `robotcar prepare | ground-truth | splits | vo-report` and
//! `kitti ground-truth` (README.md has the reference). One module per subcommand, each
//! with its own arguments; the work itself is in the `allday` library.

mod ablate;
mod average;
mod denoise;
mod eval;
mod kitti;
mod predict;
mod progress;
mod quickstart;
mod robotcar;
mod synth;
mod train;

use allday::device::DeviceSpec;
use clap::{Parser, Subcommand};
use std::sync::atomic::{AtomicBool, Ordering};

/// Raised by Ctrl-C: runs save a checkpoint and exit cleanly.
static STOP: AtomicBool = AtomicBool::new(false);

#[derive(Parser)]
#[command(name = "allday", version, about = "Self-supervised monocular depth by day and by night")]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Render a small synthetic day + night street, train the full model for a bounded
    /// time, evaluate it and write runs/quickstart/report.md (+ .html). Run it again to
    /// continue training.
    Quickstart(quickstart::QuickstartArgs),
    /// Train depth and motion networks from a configuration.
    Train(train::TrainArgs),
    /// Evaluate a checkpoint on a split of its data (synthetic, RobotCar with LiDAR truth, or a
    /// folder dataset with depth/): depth per condition (four protocols), on synthetic data the
    /// heads against truth, beside constant depth and the layout prior; Markdown + JSON.
    Eval(eval::EvalArgs),
    /// Depth for images, folders of images or list files (.txt, one path per line).
    Predict(predict::PredictArgs),
    /// The paper's Table 2 on the synthetic night street, seed repeats, the all-day pair and
    /// every run's heads (resumable; finished runs are skipped).
    Ablate(ablate::AblateArgs),
    /// Render a synthetic sequence (images and exact ground truth) to a folder.
    Synth(synth::SynthArgs),
    /// Average the network weights of checkpoints of one run into a new checkpoint (for
    /// eval and predict; it cannot be resumed).
    Average(average::AverageArgs),
    /// Neighbor2Neighbor denoising.
    Denoise {
        #[command(subcommand)]
        command: denoise::DenoiseCommand,
    },
    /// Oxford RobotCar: prepare images, write LiDAR ground truth, rebuild splits, report VO
    /// (docs/robotcar.md is the guide).
    Robotcar {
        #[command(subcommand)]
        command: robotcar::RobotcarCommand,
    },
    /// KITTI raw: depth ground truth for a split list, as Monodepth2 exports it
    /// (docs/kitti.md is the guide).
    Kitti {
        #[command(subcommand)]
        command: kitti::KittiCommand,
    },
}

/// `--device`, for the commands that run a network.
#[derive(clap::Args, Clone, Copy, Debug)]
pub struct DeviceArg {
    /// Where the networks run: cpu, cuda or cuda:N (a CUDA build only: docs/gpu.md).
    /// Default: cpu (for `train`: the configuration's `run.device`).
    #[arg(long, value_name = "cpu|cuda|cuda:N")]
    pub device: Option<DeviceSpec>,
}

impl DeviceArg {
    /// The device named (the CPU when none is), opened.
    pub fn open(self) -> anyhow::Result<candle_core::Device> {
        Ok(self.device.unwrap_or_default().open()?)
    }
}

fn run(cli: Cli) -> anyhow::Result<()> {
    match cli.command {
        Command::Quickstart(args) => {
            let device = args.device.open()?;
            quickstart::run(args, &STOP, &device)
        }
        Command::Train(args) => train::run(args, &STOP),
        Command::Eval(args) => {
            let device = args.device.open()?;
            eval::run(args, &device)
        }
        Command::Predict(args) => {
            let device = args.device.open()?;
            predict::run(args, &device)
        }
        Command::Ablate(args) => {
            let device = args.device.open()?;
            ablate::run(args, &STOP, &device)
        }
        Command::Synth(args) => synth::run(args),
        Command::Average(args) => average::run(args),
        Command::Denoise { command } => denoise::run(command),
        Command::Robotcar { command } => robotcar::run(command),
        Command::Kitti { command } => kitti::run(command),
    }
}

/// The error and its causes on one line, each cause left out where the message before
/// already quotes it (the library's errors often name their source in their own text).
fn describe(error: &anyhow::Error) -> String {
    let mut text = error.to_string();
    for cause in error.chain().skip(1) {
        let cause = cause.to_string();
        if !text.contains(&cause) {
            text.push_str(": ");
            text.push_str(&cause);
        }
    }
    text
}

fn main() {
    if std::env::var_os(allday::threads::CANDLE_SPIN_LIMIT_VAR).is_some() {
        // The user chose candle's spin limit: keep it, set the rest.
        allday::allocator::retain_freed_memory();
    } else {
        // SAFETY: first thing in the process, before any thread exists.
        #[allow(unsafe_code)]
        unsafe {
            allday::threads::configure_cpu_process()
        };
    }
    let cli = Cli::parse();
    if let Err(e) = ctrlc::set_handler(|| {
        if STOP.swap(true, Ordering::SeqCst) {
            std::process::exit(130);
        }
        eprintln!("\nstopping after this step (Ctrl-C again to quit at once)");
    }) {
        eprintln!("warning: no Ctrl-C handler: {e}");
    }
    if let Err(e) = run(cli) {
        eprintln!("error: {}", describe(&e));
        std::process::exit(1);
    }
}
