//! Can the paper's lighting head learn the night's lighting change when the geometry is
//! right? A diagnostic for issue 22, not a method: it uses the renderer's truth.
//!
//! A MotionNet with only the lighting head (its encoder, and the decoder that reads the
//! deepest feature map) learns to map the next frame, warped into the target by the *true*
//! flow, onto the target: the mean of |C . J' + B - I_t| over the pixels where the flow
//! lands inside the frame and C*_img is defined, on the training split. Then, on the test
//! split: Pearson r(C, C*_img) and the L1 of the warp with C = 1, with the learnt (C, B) and
//! with C*. In training the paper's loss gives the head this signal only where the warp
//! beats the unwarped source (auto-masking) and only through the predicted geometry; here it
//! gets it everywhere and exactly, so a low r means the head cannot represent C*.
//!
//! `cargo run --release --example lighting_head_fit -- <sequence folder> [steps] [learning rate] [noisy|clean]`
//! e.g. `runs/qs8/data/night 300 1e-4 clean` (clean: the loss compares the renderer's clean
//! frames, an ideal denoiser; the network always reads the noisy ones; `skips` as a sixth
//! argument: the decoder reads every encoder level, a deviation from the paper's head;
//! `WxH` as a seventh: the sequence's resolution when it is not the quick-start's 128x64;
//! `warped` as an eighth: the network reads the target and the next frame already warped
//! into it by the true flow, instead of the raw pair — a deviation that hands the head the
//! correspondence, to see whether finding it is what the head cannot do).

use allday::data::{Dataset, Frame, Split, SynthDataset};
use allday::nets::{MotionNet, MotionNetConfig};
use allday::ops::SeededRng;
use allday::optim::{Adam, AdamParams};
use anyhow::{Context, Result};
use candle_core::{Device, Tensor};

/// One target with its next frame warped by the true flow, the valid pixels and C*. The
/// network reads `target` and `next` (the noisy frames); the loss compares `loss_target`
/// and `warped`, from the noisy or the renderer's clean frames.
struct Pair {
    target: Tensor,
    next: Tensor,
    loss_target: Tensor,
    warped: Tensor,
    valid: Tensor,
    c_star: Vec<f32>,
}

fn image(f: &Frame, dev: &Device) -> Result<Tensor> {
    let plane: Vec<f32> = (0..3).flat_map(|c| f.pixels.iter().map(move |p| p[c])).collect();
    Ok(Tensor::from_vec(plane, (1, 3, f.height, f.width), dev)?)
}

fn pairs(data: &SynthDataset, clean: bool, warped_input: bool, dev: &Device) -> Result<Vec<Pair>> {
    (0..data.len())
        .map(|i| {
            let sample = data.sample(i)?;
            let truth = data.truth(i)?;
            let (w, h) = (truth.width, truth.height);
            if (sample.frames[0].width, sample.frames[0].height) != (w, h) {
                anyhow::bail!(
                    "the frames are read at {}x{} but the truth is {w}x{h}: pass the sequence's size",
                    sample.frames[0].width,
                    sample.frames[0].height
                );
            }
            let (target, next) = (image(&sample.frames[0], dev)?, image(&sample.frames[1], dev)?);
            let (loss_target, loss_next) = if clean {
                let load = |k: usize| -> Result<Tensor> {
                    let rgb = &sample.paths[k];
                    let name = rgb.file_name().context("frame path")?;
                    let path = rgb.parent().and_then(|d| d.parent()).context("frame path")?.join("clean").join(name);
                    image(&allday::data::load_frame(&path, (w, h))?, dev)
                };
                (load(0)?, load(1)?)
            } else {
                (target.clone(), next.clone())
            };
            let mut coords = Vec::with_capacity(w * h * 2);
            let mut valid = Vec::with_capacity(w * h);
            for (p, (flow, c)) in truth.flow.iter().zip(&truth.lighting_image).enumerate() {
                let (x, y) = ((p % w) as f32 + flow[0], (p / w) as f32 + flow[1]);
                let inside = x >= 0.0 && y >= 0.0 && x <= (w - 1) as f32 && y <= (h - 1) as f32;
                let ok = inside && c.is_finite();
                coords.extend(if ok { [x, y] } else { [-10.0, -10.0] });
                valid.push(if ok { 1f32 } else { 0.0 });
            }
            let coords = Tensor::from_vec(coords, (1, h, w, 2), dev)?;
            let warped = allday::geometry::bilinear_sample(&loss_next, &coords, allday::geometry::Padding::Zeros)?;
            let valid = Tensor::from_vec(valid, (1, 1, h, w), dev)?;
            let next = if warped_input {
                allday::geometry::bilinear_sample(&next, &coords, allday::geometry::Padding::Zeros)?
            } else {
                next
            };
            Ok(Pair { target, next, loss_target, warped, valid, c_star: truth.lighting_image })
        })
        .collect()
}

/// Mean over valid pixels of the channel-mean |a - b|.
fn masked_l1(a: &Tensor, b: &Tensor, valid: &Tensor) -> Result<Tensor> {
    let e = (a - b)?.abs()?.mean_keepdim(1)?;
    Ok(((e * valid)?.sum_all()? / valid.sum_all()?.to_scalar::<f32>()? as f64)?)
}

fn pearson(a: &[f64], b: &[f64]) -> f64 {
    let n = a.len() as f64;
    let (ma, mb) = (a.iter().sum::<f64>() / n, b.iter().sum::<f64>() / n);
    let cov: f64 = a.iter().zip(b).map(|(x, y)| (x - ma) * (y - mb)).sum();
    let (va, vb): (f64, f64) = (a.iter().map(|x| (x - ma).powi(2)).sum(), b.iter().map(|y| (y - mb).powi(2)).sum());
    cov / (va * vb).sqrt()
}

fn main() -> Result<()> {
    let args: Vec<String> = std::env::args().collect();
    let usage = "usage: lighting_head_fit <sequence folder> [steps] [learning rate] [noisy|clean] [deepest|skips] [WxH] [pair|warped]";
    let root = args.get(1).context(usage)?;
    let steps: usize = args.get(2).map_or(Ok(300), |s| s.parse()).context("steps")?;
    let lr: f64 = args.get(3).map_or(Ok(1e-4), |s| s.parse()).context("learning rate")?;
    let clean = match args.get(4).map(String::as_str) {
        None | Some("noisy") => false,
        Some("clean") => true,
        Some(other) => anyhow::bail!("loss images: expected noisy or clean, got {other:?}; {usage}"),
    };
    let skips = match args.get(5).map(String::as_str) {
        None | Some("deepest") => false,
        Some("skips") => true,
        Some(other) => anyhow::bail!("decoder input: expected deepest or skips, got {other:?}; {usage}"),
    };
    let (width, height) = match args.get(6) {
        None => (128, 64),
        Some(size) => {
            let parsed = size.split_once('x').and_then(|(w, h)| Some((w.parse().ok()?, h.parse().ok()?)));
            parsed.with_context(|| format!("size: expected WxH (the sequence's own), got {size:?}; {usage}"))?
        }
    };
    let warped_input = match args.get(7).map(String::as_str) {
        None | Some("pair") => false,
        Some("warped") => true,
        Some(other) => anyhow::bail!("network input: expected pair or warped, got {other:?}; {usage}"),
    };
    let dev = Device::Cpu;
    let open = |split| SynthDataset::open(std::path::Path::new(root), split, 1, &[0, 1], width, height);
    let (train, test) = (
        pairs(&open(Split::Train)?, clean, warped_input, &dev)?,
        pairs(&open(Split::Test)?, clean, warped_input, &dev)?,
    );
    let config = MotionNetConfig { residual_flow: false, lighting_skips: skips, ..Default::default() };
    let motion = MotionNet::new(config, &dev, 1)?;
    // The quick-start's Adam (betas 0.9 / 0.99).
    let params = AdamParams { learning_rate: lr, beta1: 0.9, beta2: 0.99, eps: 1e-8 };
    let mut adam = Adam::new(motion.params().named(), params)?;
    let mut rng = SeededRng::new(3);
    let batch = 4;
    for step in 0..steps {
        let picks: Vec<&Pair> =
            (0..batch).map(|_| Ok(&train[rng.below(train.len() as u64)? as usize])).collect::<Result<_>>()?;
        let cat = |f: fn(&Pair) -> &Tensor| Tensor::cat(&picks.iter().map(|p| f(p)).collect::<Vec<_>>(), 0);
        let (target, next, valid) = (cat(|p| &p.target)?, cat(|p| &p.next)?, cat(|p| &p.valid)?);
        let (loss_target, warped) = (cat(|p| &p.loss_target)?, cat(|p| &p.warped)?);
        let light = motion.forward(&target, &next, true)?.lighting.context("no lighting head")?;
        let loss = masked_l1(&light.apply(&warped)?, &loss_target, &valid)?;
        adam.step(&loss.backward()?)?;
        if step % 50 == 0 || step + 1 == steps {
            eprintln!("step {step}: train L1 {:.5}", loss.to_scalar::<f32>()?);
        }
    }
    let (mut c_pred, mut c_true) = (Vec::new(), Vec::new());
    let (mut l1_one, mut l1_learnt, mut l1_star) = (0.0, 0.0, 0.0);
    for p in &test {
        let light = motion.forward(&p.target, &p.next, false)?.lighting.context("no lighting head")?;
        let c = light.contrast.flatten_all()?.to_vec1::<f32>()?;
        let valid = p.valid.flatten_all()?.to_vec1::<f32>()?;
        for ((c, star), v) in c.iter().zip(&p.c_star).zip(&valid) {
            if *v > 0.0 {
                c_pred.push(*c as f64);
                c_true.push(*star as f64);
            }
        }
        let (_, _, h, w) = p.target.dims4()?;
        let star = Tensor::from_vec(
            p.c_star.iter().map(|c| if c.is_finite() { *c } else { 1.0 }).collect(),
            (1, 1, h, w),
            &dev,
        )?;
        let l1 = |a: &Tensor| -> Result<f64> { Ok(masked_l1(a, &p.loss_target, &p.valid)?.to_scalar::<f32>()? as f64) };
        l1_one += l1(&p.warped)?;
        l1_learnt += l1(&light.apply(&p.warped)?)?;
        l1_star += l1(&p.warped.broadcast_mul(&star)?)?;
    }
    let n = test.len() as f64;
    let mean_c = c_pred.iter().sum::<f64>() / c_pred.len() as f64;
    println!(
        "{root}: {steps} steps at lr {lr}, {} loss images, decoder reads {}, network input {}, {} train / {} test pairs\n\
         test: r(C, C*) {:.3}, mean C {mean_c:.3}; L1 of the true warp with C = 1 {:.5}, learnt (C, B) {:.5}, C* {:.5}",
        if clean { "clean" } else { "noisy" },
        if skips { "every encoder level" } else { "the deepest map (the paper)" },
        if warped_input { "target + next warped by the true flow" } else { "the raw pair (the paper)" },
        train.len(),
        test.len(),
        pearson(&c_pred, &c_true),
        l1_one / n,
        l1_learnt / n,
        l1_star / n
    );
    Ok(())
}
