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
use allday::data::{Split, load_batch};
use allday::method::{Batch, training_loss};
use allday::ops::SeededRng;
use allday::train::Trainer;
use candle_core::Device;
use std::path::PathBuf;

type Error = Box<dyn std::error::Error>;

/// The gradients written, by our parameter names.
const GRADIENTS: [&str; 5] = [
    "depth.decoder.10.conv.weight",
    "depth.encoder.conv1.weight",
    "motion.encoder.conv1.weight",
    "motion.pose.net.3.weight",
    "motion.pose.net.3.bias",
];

fn main() -> Result<(), Error> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let [weights, seq, out] = [0, 1, 2].map(|i| args.get(i).map(PathBuf::from));
    let (Some(weights), Some(seq), Some(out)) = (weights, seq, out) else {
        return Err("usage: same_batch WEIGHTS SEQUENCE_DIR OUT [STEPS]".into());
    };
    let steps: usize = args.get(3).map(|s| s.parse()).transpose()?.unwrap_or(20);
    // The training data path itself: the sequence's train_stride_1.txt in file order, at
    // the size it was rendered at, without augmentation.
    let mut config = Config::preset("baseline")?;
    config.data.path = seq.clone();
    let first = std::fs::read_dir(seq.join("rgb"))?.filter_map(|e| e.ok().map(|e| e.path())).min();
    let first = first.ok_or(format!("{}: no images", seq.join("rgb").display()))?;
    let (w, h) = image::image_dimensions(&first).map_err(|e| format!("{}: {e}", first.display()))?;
    (config.data.width, config.data.height) = (w as usize, h as usize);
    let dataset = allday::session::open_dataset(&config, Split::Train)?;
    let indices: Vec<usize> = (0..dataset.len().min(4)).collect();
    config.data.batch_size = indices.len();
    config.loss.in_bounds_mask = false;
    config.optim.betas = [0.9, 0.999];
    let loaded = load_batch(&*dataset, &indices, &SeededRng::new(0), false, false, &Device::Cpu)?;
    let offsets = allday::session::offsets(&config);
    let batch = Batch {
        target_input: &loaded.inputs[0],
        source_inputs: &loaded.inputs[1..],
        source_offsets: &offsets[1..],
        target_loss: &loaded.loss_images[0],
        source_loss: &loaded.loss_images[1..],
        k: &loaded.k,
        inv_k: &loaded.inv_k,
    };
    let mut trainer = Trainer::new(&config, &Device::Cpu)?;
    allday::checkpoint::load_networks(&weights, &trainer.depth, &trainer.motion)?;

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
