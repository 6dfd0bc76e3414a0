//! Our half of the learning-parity check on one real batch (issue 22, docs/results.md §5):
//! the baseline step with Monodepth2's settings on the first 4 training triplets of a
//! synthetic sequence, from given weights (an allday checkpoint folder, or one exported
//! from PyTorch by `benches/pytorch/same_batch.py export-init`), in training mode, no
//! augmentation. Writes the loss and five tensors' gradients as `.npy` into OUT, then runs
//! STEPS Adam steps (betas 0.9/0.999, lr 1e-4) on that batch and prints each step's loss.
//! `benches/pytorch/same_batch.py compare` does the same in PyTorch and compares.
//!
//! usage: cargo run --release --example same_batch -- WEIGHTS SEQUENCE_DIR OUT [STEPS]

use allday::config::Config;
use allday::geometry::Intrinsics;
use allday::method::{Batch, training_loss};
use allday::ops::SeededRng;
use allday::train::Trainer;
use candle_core::{Device, Tensor};
use std::path::{Path, PathBuf};

type Error = Box<dyn std::error::Error>;

/// The gradients written, by our parameter names.
const GRADIENTS: [&str; 5] = [
    "depth.decoder.10.conv.weight",
    "depth.encoder.conv1.weight",
    "motion.encoder.conv1.weight",
    "motion.pose.net.3.weight",
    "motion.pose.net.3.bias",
];

/// Frames `[n,3,H,W]` of the given timestamps of `seq`'s rgb folder.
fn frames(seq: &Path, stamps: &[&str]) -> Result<Tensor, Error> {
    let mut items = Vec::new();
    for stamp in stamps {
        let path = seq.join("rgb").join(format!("{stamp}.png"));
        let img = image::open(&path).map_err(|e| format!("{}: {e}", path.display()))?.to_rgb8();
        let (w, h) = (img.width() as usize, img.height() as usize);
        let mut chw = vec![0f32; 3 * w * h];
        for (i, p) in img.pixels().enumerate() {
            for c in 0..3 {
                chw[c * w * h + i] = p[c] as f32 / 255.0;
            }
        }
        items.push(Tensor::from_vec(chw, (1, 3, h, w), &Device::Cpu)?);
    }
    Ok(Tensor::cat(&items, 0)?)
}

fn intrinsics(seq: &Path) -> Result<Intrinsics, Error> {
    let path = seq.join("sequence.toml");
    let table: toml::Table = std::fs::read_to_string(&path)?.parse()?;
    let k = table.get("intrinsics").and_then(|v| v.as_table()).ok_or(format!("{}: no [intrinsics]", path.display()))?;
    let num = |key: &str| -> Result<f64, Error> {
        let v = k.get(key).ok_or(format!("{}: no intrinsics.{key}", path.display()))?;
        Ok(v.as_float().or_else(|| v.as_integer().map(|i| i as f64)).ok_or(format!("intrinsics.{key}: a number"))?)
    };
    Ok(Intrinsics::new(
        num("fx")?,
        num("fy")?,
        num("cx")?,
        num("cy")?,
        num("width")? as usize,
        num("height")? as usize,
    )?)
}

fn main() -> Result<(), Error> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let [weights, seq, out] = [0, 1, 2].map(|i| args.get(i).map(PathBuf::from));
    let (Some(weights), Some(seq), Some(out)) = (weights, seq, out) else {
        return Err("usage: same_batch WEIGHTS SEQUENCE_DIR OUT [STEPS]".into());
    };
    let steps: usize = args.get(3).map(|s| s.parse()).transpose()?.unwrap_or(20);
    let split = seq.join("splits").join("train_stride_1.txt");
    let text = std::fs::read_to_string(&split).map_err(|e| format!("{}: {e}", split.display()))?;
    let triplets: Vec<Vec<&str>> =
        text.lines().filter(|l| !l.trim().is_empty()).take(4).map(|l| l.split_whitespace().collect()).collect();
    if triplets.is_empty() || triplets.iter().any(|t| t.len() != 3) {
        return Err(format!("{}: need lines of 3 timestamps (previous, target, next)", split.display()).into());
    }
    let pick = |i: usize| -> Vec<&str> { triplets.iter().map(|t| t[i]).collect() };
    let (prev, target, next) = (frames(&seq, &pick(0))?, frames(&seq, &pick(1))?, frames(&seq, &pick(2))?);
    let camera = intrinsics(&seq)?;
    let b = triplets.len();
    let mut config = Config::preset("baseline")?;
    (config.data.width, config.data.height, config.data.batch_size) = (camera.width, camera.height, b);
    config.loss.in_bounds_mask = false;
    config.optim.betas = [0.9, 0.999];
    let mut trainer = Trainer::new(&config, &Device::Cpu)?;
    allday::checkpoint::load_networks(&weights, &trainer.depth, &trainer.motion)?;
    let (k, inv_k) = (camera.to_tensor(b, &Device::Cpu)?, camera.inverse_to_tensor(b, &Device::Cpu)?);
    let sources = [prev, next];
    let batch = Batch::same_frames(&target, &sources, &[-1, 1], &k, &inv_k);

    let losses = training_loss(&trainer.depth, &trainer.motion, &batch, &config, &mut SeededRng::new(0), true)?;
    let grads = allday::ops::backward(&losses.total)?;
    std::fs::create_dir_all(&out)?;
    let loss = losses.total.to_scalar::<f32>()?;
    allday::geometry::npy::write_npy(&out.join("loss.npy"), &[1], &[loss])?;
    for (prefix, params) in [("depth", trainer.depth.params()), ("motion", trainer.motion.params())] {
        for (name, var) in params.named() {
            let full = format!("{prefix}.{name}");
            if GRADIENTS.contains(&full.as_str()) {
                let g = grads.get(var.as_tensor()).ok_or(format!("no gradient for {full}"))?;
                let values = g.flatten_all()?.to_vec1::<f32>()?;
                allday::geometry::npy::write_npy(&out.join(format!("grad.{full}.npy")), g.dims(), &values)?;
            }
        }
    }
    println!("loss {loss:.7}");
    for i in 0..steps {
        let report = trainer.step(&batch)?;
        println!("step {i} loss {:.6}", report.loss);
    }
    Ok(())
}
