//! `allday quickstart`: the whole method on this machine in minutes, with no download —
//! a synthetic street rendered by day and by night, its loss images made by the shipped
//! denoiser behind the guard (scored against the clean frames), the full model trained with the `quickstart` preset for the rest
//! of the budget (in chunks, each followed by an evaluation on the day and night test
//! splits: the report's learning curve), then a report comparing it with the untrained
//! network, a constant-depth predictor and the layout prior. Running it again continues
//! from the last checkpoint with a fresh budget.

use super::study::{abs_rel, depth_strip, evaluate_checkpoint, first_of, render_street, test_split, write_report};
use crate::config::Config;
use crate::denoised::LossImages;
use crate::error::{AlldayError, Result};
use crate::evaluate::{Evaluation, Predictor, evaluate_synth, layout_prior, markdown};
use crate::run::{Event, StopReason, validate};
use crate::session::{Preparation, Split, open_dataset, train_session};
use crate::train::Trainer;
use allday_synth::Condition;
use candle_core::Device;
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};
use std::sync::atomic::AtomicBool;
use std::time::Instant;

/// The quick-start's knobs.
#[derive(Clone, Debug)]
pub struct QuickstartOptions {
    /// Output folder (data, run, report).
    pub dir: PathBuf,
    /// Wall-clock budget of this invocation, minutes, everything included.
    pub minutes: f64,
    /// Frames rendered per condition.
    pub frames: usize,
    /// Street and run seed.
    pub seed: u64,
    /// The camera's resolution as a multiple of the training size (per axis, 1-4): the
    /// street is rendered at it, with the renderer's per-pixel noise, and the trainer
    /// downsamples, as real pipelines do (RobotCar's 1280x960 to 640x384). At 2 the night's
    /// raw frames reach the training size 9 dB closer to clean (docs/results.md §12).
    pub capture_scale: usize,
}

impl Default for QuickstartOptions {
    fn default() -> Self {
        QuickstartOptions {
            dir: PathBuf::from("runs/quickstart"),
            minutes: 10.0,
            frames: 300,
            seed: 7,
            capture_scale: 1,
        }
    }
}

/// What the quick-start reports as it goes.
#[derive(Debug)]
pub enum QuickstartEvent<'a> {
    /// A phase begins.
    Phase(&'a str),
    /// Rendering: (done, total).
    Rendered(usize, usize),
    /// Denoiser preparation.
    Preparing(&'a Preparation),
    /// A training event.
    Training(&'a Event<'a>),
    /// One entry of the learning progress.
    Progress(&'a ProgressRow),
}

/// The test Abs Rel by day and at night after some training.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ProgressRow {
    /// Steps taken.
    pub steps: usize,
    /// Training minutes so far.
    pub minutes: f64,
    /// Abs Rel at night (tau = 50 m).
    pub night_abs_rel: Option<f64>,
    /// Abs Rel by day.
    pub day_abs_rel: Option<f64>,
}

/// The fraction of each invocation's training time after which the learning rate decays
/// (Monodepth2 decays after 15 of its 20 epochs). Without it the quick-start's curve
/// wandered by up to 0.3 Abs Rel between checkpoints 50 steps apart; with the decay at the
/// same point of a 436-step run it held (docs/results.md, "Making it learn" §7).
pub const DECAY_POINT: f64 = 0.75;

/// The fraction of each invocation's training time after which the networks' weights are
/// averaged (`run.average_from`, every `run.average_every` steps): the report's model is
/// the mean over the last half (docs/results.md §7: a small run wanders by 0.1 Abs Rel
/// between checkpoints; the mean of its last half does not).
pub const AVERAGE_POINT: f64 = 0.5;

/// The protocol the progress and the headline use.
pub const HEADLINE: &str = "tau=50 m, tau'=100 m";

/// The training configuration of the quick-start under `dir`.
pub fn quickstart_config(dir: &Path, seed: u64) -> Result<Config> {
    let mut c = Config::preset("quickstart")?;
    c.seed = seed;
    c.data.path = dir.join("data");
    c.run.dir = dir.join("train");
    Ok(c)
}

fn read_progress(path: &Path) -> Vec<ProgressRow> {
    std::fs::read_to_string(path).ok().and_then(|t| serde_json::from_str(&t).ok()).unwrap_or_default()
}

/// Runs the quick-start; returns the report's path.
pub fn quickstart(
    options: &QuickstartOptions,
    stop: &AtomicBool,
    device: &Device,
    mut on_event: impl FnMut(QuickstartEvent<'_>),
) -> Result<PathBuf> {
    let started = Instant::now();
    let deadline_s = options.minutes * 60.0;
    let config = quickstart_config(&options.dir, options.seed)?;
    if !(1..=4).contains(&options.capture_scale) {
        return Err(AlldayError::Invalid {
            arg: "capture_scale",
            reason: format!("must be 1 to 4 (times the training size), got {}", options.capture_scale),
        });
    }
    let size = (config.data.width * options.capture_scale, config.data.height * options.capture_scale);
    on_event(QuickstartEvent::Phase("rendering a synthetic street by day and by night"));
    for (i, condition) in [Condition::Day, Condition::Night].into_iter().enumerate() {
        let dir = config.data.path.join(condition.to_string());
        render_street(&dir, condition, options.frames, size, options.seed, |d, t| {
            on_event(QuickstartEvent::Rendered(i * t + d, 2 * t))
        })?;
    }
    let test = test_split(&config, &config.data.path)?;
    // The denoiser and the denoised loss images first (cached: the training chunks below
    // find them ready), so that the chunks' time limits see what is left of the budget.
    on_event(QuickstartEvent::Phase("preparing the loss images (the shipped denoiser behind its guard)"));
    let train = open_dataset(&config, Split::Train)?;
    let loss_images = crate::session::prepare_loss_images(&config, train.as_ref(), device, |p| {
        on_event(QuickstartEvent::Preparing(&p))
    })?;
    let loss_quality = loss_image_quality(&loss_images, (config.data.width, config.data.height))?;
    let progress_path = options.dir.join("progress.json");
    let mut progress = read_progress(&progress_path);
    // Evaluation of the final models takes about a minute at this size; keep it in the budget.
    let reserve_s = 60.0;
    // Monodepth2's step decay, by time: the last quarter of this invocation's training time
    // at `optim.decay_factor` times the learning rate (the step count is not known ahead).
    let training_start_s = started.elapsed().as_secs_f64();
    let training_s = (deadline_s - reserve_s - training_start_s).max(0.0);
    let decay_at_s = training_start_s + DECAY_POINT * training_s;
    let average_at_s = training_start_s + AVERAGE_POINT * training_s;
    let mut first_chunk = true;
    let mut steps_done = crate::checkpoint::latest(&config.run.dir)
        .and_then(|c| crate::checkpoint::read_state(&c).ok())
        .map_or(0, |s| s.step);
    let mut average_from = None;
    loop {
        let now_s = started.elapsed().as_secs_f64();
        let left_s = deadline_s - now_s - reserve_s;
        if left_s < 20.0 && !first_chunk {
            break;
        }
        // Chunks of a sixth of the budget (at least 1.5 minutes): the learning curve gets
        // five or more points in the default 10 minutes. A chunk ends at the averaging
        // and at the decay point.
        let decayed = now_s >= decay_at_s;
        let averaging = now_s >= average_at_s;
        let mut chunk_min = (left_s / 60.0).clamp(0.25, (options.minutes / 6.0).max(1.5));
        for point_s in [average_at_s, decay_at_s] {
            if now_s < point_s {
                chunk_min = chunk_min.min(((point_s - now_s) / 60.0).max(0.25));
            }
        }
        let mut run = config.clone();
        run.run.max_minutes = chunk_min;
        if decayed {
            run.optim.learning_rate *= config.optim.decay_factor;
        }
        if averaging {
            run.run.average_from = *average_from.get_or_insert(steps_done.max(1));
        }
        on_event(QuickstartEvent::Phase("training"));
        let resume = crate::checkpoint::latest(&run.run.dir).is_some();
        // The two callbacks are never active at once; they share the caller's one.
        let shared = std::cell::RefCell::new(&mut on_event);
        let summary = train_session(
            &run,
            resume,
            stop,
            device,
            |p| (shared.borrow_mut())(QuickstartEvent::Preparing(&p)),
            |e| (shared.borrow_mut())(QuickstartEvent::Training(&e)),
        )?;
        first_chunk = false;
        steps_done = summary.steps;
        let checkpoint = summary.last_checkpoint.clone();
        let evaluation =
            evaluate_checkpoint(&config, checkpoint.as_deref(), &config.data.path, crate::data::Split::Test, device)?;
        let row = ProgressRow {
            steps: summary.steps,
            minutes: summary.elapsed_s / 60.0,
            night_abs_rel: abs_rel(&evaluation, "night", HEADLINE),
            day_abs_rel: abs_rel(&evaluation, "day", HEADLINE),
        };
        on_event(QuickstartEvent::Progress(&row));
        progress.retain(|r| r.steps != row.steps);
        progress.push(row);
        std::fs::write(&progress_path, serde_json::to_string_pretty(&progress).unwrap_or_default())
            .map_err(|source| AlldayError::Write { path: progress_path.clone(), source })?;
        if matches!(summary.stop, StopReason::Interrupted | StopReason::NonFinite | StopReason::Finished) {
            break;
        }
    }
    on_event(QuickstartEvent::Phase("evaluating and writing the report"));
    let wall_s = started.elapsed().as_secs_f64();
    let invocation = Invocation { progress: &progress, loss_quality: &loss_quality, wall_s, average_from };
    report(options, &config, &test, &invocation, device)
}

/// The loss images of one condition against the renderer's clean frames.
#[derive(Clone, Debug, PartialEq)]
pub struct LossImageQuality {
    /// `day` or `night`.
    pub condition: String,
    /// Training frames of the condition.
    pub frames: usize,
    /// Frames the guard let the denoiser into (weight > 0).
    pub denoised: usize,
    /// Frames scored (at most 40, evenly spaced).
    pub scored: usize,
    /// Mean PSNR of the raw frames against the clean ones, dB.
    pub raw_db: f64,
    /// Mean PSNR of the loss images against the clean ones, dB.
    pub loss_db: f64,
}

/// Scores the loss images of a rendered street (`<condition>/rgb/<frame>.png` beside
/// `<condition>/clean/<frame>.png`) against its clean frames, per condition, at `size`
/// (width, height): the training size, where the loss compares them. A street rendered
/// above it is resized as the loader resizes it, so the score is what the loss sees.
pub fn loss_image_quality(loss: &LossImages, size: (usize, usize)) -> Result<Vec<LossImageQuality>> {
    let condition_of = |p: &Path| {
        p.parent().and_then(Path::parent).and_then(Path::file_name).map(|n| n.to_string_lossy().into_owned())
    };
    let mut rows: Vec<LossImageQuality> = Vec::new();
    let mut groups: Vec<(String, Vec<&(PathBuf, allday_denoise::Guarded)>)> = Vec::new();
    for entry in &loss.frames {
        let condition = condition_of(&entry.0).unwrap_or_default();
        match groups.iter_mut().find(|g| g.0 == condition) {
            Some(g) => g.1.push(entry),
            None => groups.push((condition, vec![entry])),
        }
    }
    for (condition, frames) in groups {
        let stride = frames.len().div_ceil(40).max(1);
        let (mut raw_db, mut loss_db, mut scored) = (0.0, 0.0, 0);
        for (raw, _) in frames.iter().step_by(stride).copied() {
            let (Some(dir), Some(name)) = (raw.parent().and_then(Path::parent), raw.file_name()) else { continue };
            let clean = dir.join("clean").join(name);
            let Some(loss_file) = loss.map.get(raw) else { continue };
            if !clean.is_file() {
                continue;
            }
            let open = |p: &Path| crate::data::load_frame(p, size);
            let truth = open(&clean)?;
            raw_db += allday_denoise::quality::psnr(&open(raw)?, &truth)?;
            loss_db += allday_denoise::quality::psnr(&open(loss_file)?, &truth)?;
            scored += 1;
        }
        if scored > 0 {
            rows.push(LossImageQuality {
                denoised: frames.iter().filter(|(_, g)| g.weight > 0.0).count(),
                frames: frames.len(),
                condition,
                scored,
                raw_db: raw_db / scored as f64,
                loss_db: loss_db / scored as f64,
            });
        }
    }
    Ok(rows)
}

/// What an invocation measured on its way, for its report.
struct Invocation<'a> {
    /// The learning curve so far (every invocation's chunks).
    progress: &'a [ProgressRow],
    /// The loss images against the clean frames.
    loss_quality: &'a [LossImageQuality],
    /// Wall-clock seconds of this invocation.
    wall_s: f64,
    /// The step this invocation's weight average started at, if it got there.
    average_from: Option<usize>,
}

fn report(
    options: &QuickstartOptions,
    config: &Config,
    test: &crate::data::SynthDataset,
    invocation: &Invocation<'_>,
    device: &Device,
) -> Result<PathBuf> {
    let Invocation { progress, loss_quality, wall_s, average_from } = *invocation;
    let checkpoint = crate::checkpoint::latest(&config.run.dir);
    let state = checkpoint.as_deref().map(crate::checkpoint::read_state).transpose()?;
    let last = Trainer::new(config, device)?;
    if let Some(dir) = &checkpoint {
        crate::checkpoint::load_networks(dir, &last.depth, &last.motion)?;
    }
    // The weight average of this invocation's last half, where it is as new as the last
    // checkpoint (an older one is left from an earlier invocation).
    let average_dir = crate::checkpoint::average_dir(&config.run.dir);
    let average_state = crate::checkpoint::read_state(&average_dir)
        .ok()
        .filter(|a| Some(a.average_from) == average_from && state.as_ref().is_some_and(|s| s.step == a.step));
    let averaged = match &average_state {
        Some(_) => {
            let t = Trainer::new(config, device)?;
            crate::checkpoint::load_networks(&average_dir, &t.depth, &t.motion)?;
            Some(t)
        }
        None => None,
    };
    let trained = averaged.as_ref().unwrap_or(&last);
    let untrained = Trainer::new(config, device)?;
    let eval = |t: &Trainer| -> Result<Evaluation> {
        evaluate_synth(Predictor::Networks { depth: &t.depth, motion: &t.motion }, config, test, device)
    };
    let (e_trained, e_untrained) = (eval(trained)?, eval(&untrained)?);
    let e_last = if averaged.is_some() { Some(eval(&last)?) } else { None };
    let e_constant = evaluate_synth(Predictor::ConstantDepth, config, test, device)?;
    let prior = layout_prior(open_dataset(config, Split::Train)?.as_ref())?;
    let e_prior = evaluate_synth(Predictor::LayoutPrior(&prior), config, test, device)?;
    let val = open_dataset(config, Split::Val)?;
    let (v_trained, v_untrained) =
        (validate(trained, val.as_ref(), device)?, validate(&untrained, val.as_ref(), device)?);
    let relative = 100.0 * (1.0 - v_trained.photometric / v_untrained.photometric);

    let out = options.dir.join("report");
    std::fs::create_dir_all(&out).map_err(|source| AlldayError::Write { path: out.clone(), source })?;
    let mut images = String::new();
    for condition in ["day", "night"] {
        let Some(index) = first_of(test, condition) else { continue };
        let png = out.join(format!("{condition}.png"));
        let strip = depth_strip(&trained.depth, config, test, index, 3, device)?;
        strip.save(&png).map_err(|e| AlldayError::image_write(&png, e))?;
        images.push_str(&format!(
            "**{condition}** — input, predicted depth, true depth:\n\n![{condition}]({condition}.png)\n\n"
        ));
    }
    let curve = config.run.dir.join("loss.svg");
    if curve.is_file() {
        let _ = std::fs::copy(&curve, out.join("loss.svg"));
    }
    let steps = state.as_ref().map_or(0, |s| s.step);
    let train_min = state.as_ref().map_or(0.0, |s| s.elapsed_s / 60.0);
    let f3 = |v: Option<f64>| v.map_or("–".to_string(), |v| format!("{v:.3}"));
    let verdict = verdict(&e_trained, &e_constant, &e_prior, steps, train_min);
    let mut md = format!(
        "# allday quick-start report\n\n\
         The full model (lighting transform, residual flow, denoised loss images) trained from scratch on a \
         synthetic street by day and by night{capture}, `{w}x{h}`, batch {b}, learning rate {lr:e} (times {decay} for the last \
         quarter of each invocation's training time), seed {seed}; \
         {steps} steps in {train_min:.1} training minutes ({wall:.1} minutes of wall clock in this invocation, \
         rendering and denoiser included). {model} The denoiser: {denoiser}.\n\n{verdict}\n\n\
         ## Validation photometric loss\n\nOn the validation frames ({vn}), networks in eval mode, raw frames as loss images.\n\n\
         | Model | photometric loss |\n|---|---:|\n| trained | {vt:.4} |\n| untrained | {vu:.4} |\n\n\
         The trained network's validation photometric loss is {relative:.1} % below the untrained one's.\n\n\
         ## Test metrics\n\nMedian-scaled, ground truth from the renderer. The layout prior uses the training \
         split's truth: it is a reference, not a method.\n\n",
        w = config.data.width,
        h = config.data.height,
        capture = match options.capture_scale {
            1 => String::new(),
            k => format!(
                " (rendered at `{}x{}` and downsampled: a camera {k}x the training size per axis)",
                config.data.width * k,
                config.data.height * k
            ),
        },
        b = config.data.batch_size,
        lr = config.optim.learning_rate,
        decay = config.optim.decay_factor,
        seed = config.seed,
        wall = wall_s / 60.0,
        denoiser = denoiser_sentence(config, loss_quality),
        model = match (&average_state, average_from) {
            (Some(a), Some(from)) => format!(
                "The model reported is the mean of the networks' weights over the last half of this invocation's \
                 training ({} sets, every {} steps from step {from} to {}; the last checkpoint's numbers beside it).",
                state.as_ref().map_or(0, |s| s.average_count),
                config.run.average_every,
                a.step
            ),
            _ => "The model reported is the last checkpoint.".to_string(),
        },
        vn = v_trained.samples,
        vt = v_trained.photometric,
        vu = v_untrained.photometric,
    );
    let mut rows = vec![("trained", &e_trained)];
    if let Some(e) = &e_last {
        rows.push(("trained, last checkpoint", e));
    }
    rows.extend([
        ("untrained", &e_untrained),
        ("constant depth", &e_constant),
        ("layout prior (training truth)", &e_prior),
    ]);
    md.push_str(&markdown(&rows));
    let reference = |e: &Evaluation, condition: &str| f3(abs_rel(e, condition, HEADLINE));
    md.push_str(&format!(
        "## Learning progress (test split, Abs Rel, {HEADLINE})\n\n\
         References: constant depth {} by day, {} at night; the layout prior (one fixed map, the per-pixel \
         median of the training frames' true depth) {} by day, {} at night.\n\n\
         | steps | training minutes | day | night |\n|---:|---:|---:|---:|\n",
        reference(&e_constant, "day"),
        reference(&e_constant, "night"),
        reference(&e_prior, "day"),
        reference(&e_prior, "night"),
    ));
    for r in progress {
        md.push_str(&format!("| {} | {:.1} | {} | {} |\n", r.steps, r.minutes, f3(r.day_abs_rel), f3(r.night_abs_rel)));
    }
    md.push_str(&format!("\n## Loss curve\n\n![loss](loss.svg)\n\n## Depth\n\n{images}"));
    md.push_str(&format!("## Reproduce\n\n```\n{}\n```\n", reproduce_command(options)));
    let path = out.join("report.md");
    write_report(&path, &md)?;
    Ok(path)
}

/// The command line that repeats this run: every option that differs from the default.
/// (The seed is not a command-line option: a run of another seed is not reproducible from
/// the binary, so the line names it.)
fn reproduce_command(options: &QuickstartOptions) -> String {
    let defaults = QuickstartOptions::default();
    let mut line = format!("allday quickstart --minutes {} --dir {}", options.minutes, options.dir.display());
    if options.frames != defaults.frames {
        line.push_str(&format!(" --frames {}", options.frames));
    }
    if options.capture_scale != defaults.capture_scale {
        line.push_str(&format!(" --capture-scale {}", options.capture_scale));
    }
    if options.seed != defaults.seed {
        line.push_str(&format!("  # seed {} (QuickstartOptions::seed; no command-line option)", options.seed));
    }
    line
}

/// Which denoiser made the loss images, and what it did to them.
fn denoiser_sentence(config: &Config, quality: &[LossImageQuality]) -> String {
    let r = &config.repairs;
    let mut s = if r.denoiser.as_os_str().is_empty() {
        "the Neighbor2Neighbor model shipped with allday (trained on synthetic noisy frames only)".to_string()
    } else {
        format!("`{}`", r.denoiser.display())
    };
    if r.denoiser_finetune_steps > 0 {
        s += &format!(", fine-tuned {} steps on the training frames", r.denoiser_finetune_steps);
    }
    if r.denoise_guard {
        s += &format!(
            ", behind the guard (raw frame below estimated noise sigma {}, denoised above {})",
            r.guard_raw_below, r.guard_denoised_above
        );
    }
    let parts: Vec<String> = quality
        .iter()
        .map(|q| {
            format!(
                "{}: {} of {} frames denoised, loss images {:.2} dB against {:.2} dB for the raw frames ({:+.2} dB, PSNR \
                 against the renderer's clean frames at the training size, {} frames)",
                q.condition,
                q.denoised,
                q.frames,
                q.loss_db,
                q.raw_db,
                q.loss_db - q.raw_db,
                q.scored
            )
        })
        .collect();
    if !parts.is_empty() {
        s += &format!(". Its loss images — {}", parts.join("; "));
    }
    s
}

/// One sentence per condition: the trained model's Abs Rel against constant depth and the
/// layout prior, as ratios.
fn verdict(trained: &Evaluation, constant: &Evaluation, prior: &Evaluation, steps: usize, minutes: f64) -> String {
    let parts: Vec<String> = ["day", "night"]
        .into_iter()
        .filter_map(|condition| {
            let a = abs_rel(trained, condition, HEADLINE)?;
            let (c, p) = (abs_rel(constant, condition, HEADLINE)?, abs_rel(prior, condition, HEADLINE)?);
            Some(format!(
                "{condition} **{a:.3}** = {:.2}x constant depth ({c:.3}), {:.2}x the layout prior ({p:.3})",
                a / c,
                a / p
            ))
        })
        .collect();
    format!("After {steps} steps ({minutes:.1} training minutes), test Abs Rel ({HEADLINE}): {}.", parts.join("; "))
}

#[cfg(test)]
mod tests {
    use super::*;
    use allday_denoise::{Guarded, Image};

    /// A 8x4 night frame whose noise is a checkerboard of +-25/255 around a flat clean
    /// 102/255: at its own size its PSNR is 20 log10(255 / 25) = 20.17 dB; the loader's 2x
    /// downsampling averages the checkerboard away, so at 4x2 it is far cleaner.
    #[test]
    fn loss_images_are_scored_at_the_training_size() -> std::result::Result<(), Box<dyn std::error::Error>> {
        let street = tempfile::tempdir()?;
        let (rgb, clean) = (street.path().join("night/rgb"), street.path().join("night/clean"));
        std::fs::create_dir_all(&rgb)?;
        std::fs::create_dir_all(&clean)?;
        let value = |v: u8| [v as f32 / 255.0; 3];
        let noisy: Vec<[f32; 3]> = (0..32).map(|i| value(if (i % 8 + i / 8) % 2 == 0 { 77 } else { 127 })).collect();
        let raw = rgb.join("000000.png");
        Image::new(8, 4, noisy)?.save_png(&raw)?;
        Image::new(8, 4, vec![value(102); 32])?.save_png(&clean.join("000000.png"))?;
        let loss = LossImages {
            map: [(raw.clone(), raw.clone())].into_iter().collect(),
            frames: vec![(raw, Guarded { sigma: 0.1, weight: 1.0 })],
        };
        let score = |size| -> std::result::Result<LossImageQuality, Box<dyn std::error::Error>> {
            loss_image_quality(&loss, size)?.into_iter().next().ok_or_else(|| "no condition scored".into())
        };
        let rendered = score((8, 4))?;
        assert_eq!(
            (rendered.condition.as_str(), rendered.frames, rendered.denoised, rendered.scored),
            ("night", 1, 1, 1)
        );
        assert!((rendered.raw_db - 20.172).abs() < 0.01, "{rendered:?}");
        assert_eq!(rendered.loss_db, rendered.raw_db);
        let training = score((4, 2))?;
        assert!(training.raw_db > rendered.raw_db + 6.0, "{training:?}");
        Ok(())
    }

    #[test]
    fn the_reproduce_line_names_every_option_that_differs_from_the_default() {
        let default = QuickstartOptions::default();
        assert_eq!(reproduce_command(&default), "allday quickstart --minutes 10 --dir runs/quickstart");
        let options =
            QuickstartOptions { dir: "runs/qsCS2".into(), minutes: 50.0, frames: 200, capture_scale: 2, ..default };
        assert_eq!(
            reproduce_command(&options),
            "allday quickstart --minutes 50 --dir runs/qsCS2 --frames 200 --capture-scale 2"
        );
    }
}
