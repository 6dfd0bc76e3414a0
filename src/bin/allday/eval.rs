//! `allday eval`: a checkpoint's networks, or another method's maps, scored on a split
//! beside constant depth and the layout prior.

use crate::train::checkpoint_config;
use allday::config::{Config, DataSource};
use allday::data::{Dataset, KittiDataset, Split, SynthDataset};
use allday::evaluate::{
    Evaluation, ExternalMaps, MapKind, Predictor, evaluate_dataset, evaluate_kitti, evaluate_synth, layout_prior,
    markdown,
};
use anyhow::{Context, bail};
use candle_core::Device;
use std::path::PathBuf;

#[derive(clap::Args)]
pub struct EvalArgs {
    /// Checkpoint folder (runs/<run>/checkpoints/step-* or best); optional with
    /// --predictions (then --data and --set describe the data).
    #[arg(long, required_unless_present = "predictions")]
    checkpoint: Option<PathBuf>,
    /// Score another method's maps instead of the checkpoint's networks: one .npy of
    /// [N, H, W] (Monodepth2's --ext_disp_to_eval habit) or a folder of [H, W] .npy files
    /// in name order, one per sample of the split in its order.
    #[arg(long)]
    predictions: Option<PathBuf>,
    /// What --predictions holds.
    #[arg(long, value_enum, default_value_t = MapKind::Depth)]
    kind: MapKind,
    /// Override a configuration key (repeatable), e.g. `--set data.source=folder`.
    #[arg(long = "set", value_name = "KEY=VALUE")]
    set: Vec<String>,
    /// Dataset folder; default: the checkpoint's `data.path`.
    #[arg(long)]
    data: Option<PathBuf>,
    /// Which split.
    #[arg(long, value_enum, default_value_t = EvalSplit::Test)]
    split: EvalSplit,
    /// Output Markdown file (JSON beside it).
    #[arg(long, default_value = "eval.md")]
    out: PathBuf,
    #[command(flatten)]
    pub device: crate::DeviceArg,
}

/// `eval --split`: the held-out splits.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
enum EvalSplit {
    /// The test split.
    Test,
    /// The validation split.
    Val,
}

impl EvalSplit {
    fn split(self) -> Split {
        match self {
            EvalSplit::Test => Split::Test,
            EvalSplit::Val => Split::Val,
        }
    }

    fn name(self) -> &'static str {
        match self {
            EvalSplit::Test => "test",
            EvalSplit::Val => "val",
        }
    }
}

/// The split opened for scoring: each source has its own evaluation (the synthetic
/// street's heads against truth, KITTI's protocol, LiDAR or folder truth).
enum EvalData {
    Synth(SynthDataset),
    Kitti(KittiDataset),
    Other { data: Box<dyn Dataset>, label: &'static str },
}

impl EvalData {
    fn open(c: &Config, split: Split) -> allday::Result<Self> {
        let d = &c.data;
        let offsets = allday::session::offsets(c);
        Ok(match d.source {
            DataSource::Synth => EvalData::Synth(SynthDataset::open(&d.path, split, 1, &offsets, d.width, d.height)?),
            DataSource::Kitti => {
                EvalData::Kitti(KittiDataset::open(&d.path, &d.split_dir, split, 1, &offsets, d.width, d.height)?)
            }
            // Prepared RobotCar with LiDAR ground truth under <data.path>/ground_truth, or a
            // folder dataset with depth/ beside images/.
            DataSource::Robotcar => {
                EvalData::Other { data: allday::session::open_dataset(c, split)?, label: "robotcar" }
            }
            DataSource::Folder => EvalData::Other { data: allday::session::open_dataset(c, split)?, label: "folder" },
        })
    }

    fn len(&self) -> usize {
        match self {
            EvalData::Synth(d) => d.len(),
            EvalData::Kitti(d) => d.len(),
            EvalData::Other { data, .. } => data.len(),
        }
    }

    fn score(&self, predictor: Predictor<'_>, c: &Config, device: &Device) -> allday::Result<Evaluation> {
        match self {
            EvalData::Synth(d) => evaluate_synth(predictor, c, d, device),
            EvalData::Kitti(d) => evaluate_kitti(predictor, c, d, device),
            EvalData::Other { data, label } => evaluate_dataset(predictor, c, data.as_ref(), label, device),
        }
    }
}

pub fn run(args: EvalArgs, device: &Device) -> anyhow::Result<()> {
    let EvalArgs { checkpoint, predictions, kind, set, data, split, out, .. } = args;
    let mut c = match &checkpoint {
        Some(dir) => checkpoint_config(dir)?,
        None if data.is_none() => {
            bail!("--predictions without --checkpoint needs --data (and --set for its size and source)")
        }
        None => Config::preset("full")?,
    };
    if let Some(d) = data {
        c.data.path = d;
    }
    let c = c.with_overrides(&set)?;
    let data = EvalData::open(&c, split.split())?;
    let (subject, model) = match (&predictions, &checkpoint) {
        (Some(path), _) => {
            let maps = ExternalMaps::read(path, kind, data.len())?;
            (path.clone(), data.score(Predictor::Maps(&maps), &c, device)?)
        }
        (None, Some(dir)) => {
            let trainer = allday::train::Trainer::new(&c, device)?;
            allday::checkpoint::load_networks(dir, &trainer.depth, &trainer.motion)?;
            let networks = Predictor::Networks { depth: &trainer.depth, motion: &trainer.motion };
            (dir.clone(), data.score(networks, &c, device)?)
        }
        (None, None) => bail!("--checkpoint or --predictions is required"),
    };
    let constant = data.score(Predictor::ConstantDepth, &c, device)?;
    // The layout prior needs the training split's truth; without it, the table has none.
    let prior = allday::session::open_dataset(&c, Split::Train).and_then(|train| layout_prior(train.as_ref())).ok();
    let layout = prior.as_deref().map(|p| data.score(Predictor::LayoutPrior(p), &c, device)).transpose()?;
    let label = if predictions.is_some() { "predictions" } else { "model" };
    let mut rows = vec![(label, &model), ("constant depth", &constant)];
    if let Some(l) = &layout {
        rows.push(("layout prior (training truth)", l));
    }
    let md = format!(
        "# Evaluation of {}\n\nSplit `{}` of {}.\n\n{}",
        subject.display(),
        split.name(),
        c.data.path.display(),
        markdown(&rows)
    );
    std::fs::write(&out, &md).with_context(|| format!("writing {}", out.display()))?;
    let json = out.with_extension("json");
    let body = serde_json::json!({
        "checkpoint": checkpoint,
        "predictions": predictions,
        "split": split.name(),
        "model": model,
        "constant_depth": constant,
        "layout_prior": layout,
    });
    std::fs::write(&json, serde_json::to_string_pretty(&body)?)
        .with_context(|| format!("writing {}", json.display()))?;
    println!("{md}");
    eprintln!("wrote {} and {}", out.display(), json.display());
    Ok(())
}
