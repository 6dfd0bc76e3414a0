//! `allday ablate`: the paper's Table 2 on the synthetic benchmark — trained on the night
//! street, evaluated on its night test split at tau = 30 m — for the baseline, the
//! baseline with NIT, with NIT and denoising, and the full model at stride 1, and the
//! baseline, the baseline with NIT and the full model at stride 2, every run with the same step budget and seed, plus the full model
//! again with a second seed for the seed-to-seed spread. Runs are resumable and finished
//! ones are skipped, so an interrupted study continues where it stopped.

use super::study::{evaluate_checkpoint, render_street, test_split, write_report};
use crate::config::Config;
use crate::error::{AlldayError, Result};
use crate::evaluate::{Evaluation, Predictor, evaluate_synth};
use crate::run::Event;
use crate::session::{Preparation, Split, open_dataset, train_session};
use allday_eval::{DepthErrors, markdown_table};
use allday_synth::Condition;
use candle_core::Device;
use serde::{Deserialize, Serialize};
use std::path::PathBuf;
use std::sync::atomic::AtomicBool;

/// The study's knobs.
#[derive(Clone, Debug)]
pub struct AblateOptions {
    /// Output folder.
    pub dir: PathBuf,
    /// Optimiser steps per run.
    pub steps: usize,
    /// Night frames rendered.
    pub frames: usize,
    /// Seed of the street and of every run but the spread run.
    pub seed: u64,
}

impl Default for AblateOptions {
    fn default() -> Self {
        AblateOptions { dir: PathBuf::from("runs/ablate"), steps: 250, frames: 400, seed: 7 }
    }
}

/// One run of the study.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Variant {
    /// Row label.
    pub label: &'static str,
    /// Folder name.
    pub name: &'static str,
    /// Preset (repairs).
    pub preset: &'static str,
    /// Intra-triplet stride.
    pub stride: usize,
    /// Added to the study's seed.
    pub seed_offset: u64,
}

/// Table 2's rows, then the seed repeat.
pub const VARIANTS: [Variant; 8] = [
    Variant { label: "baseline, stride 1", name: "baseline-s1", preset: "baseline", stride: 1, seed_offset: 0 },
    Variant { label: "+ NIT, stride 1", name: "nit-s1", preset: "nit", stride: 1, seed_offset: 0 },
    Variant { label: "+ NIT + denoising, stride 1", name: "nit-dn-s1", preset: "nit-dn", stride: 1, seed_offset: 0 },
    Variant { label: "full, stride 1", name: "full-s1", preset: "full", stride: 1, seed_offset: 0 },
    Variant { label: "baseline, stride 2", name: "baseline-s2", preset: "baseline", stride: 2, seed_offset: 0 },
    Variant { label: "+ NIT, stride 2", name: "nit-s2", preset: "nit", stride: 2, seed_offset: 0 },
    Variant { label: "full, stride 2", name: "full-s2", preset: "full", stride: 2, seed_offset: 0 },
    Variant { label: "full, stride 1, second seed", name: "full-s1-seed2", preset: "full", stride: 1, seed_offset: 1 },
];

/// The protocol of the paper's Table 2.
pub const PROTOCOL: &str = "tau=30 m, tau'=100 m";

/// What a finished run leaves in `done.json`.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct RunResult {
    /// Steps trained.
    pub steps: usize,
    /// Training minutes.
    pub minutes: f64,
    /// Night test errors under [`PROTOCOL`]: Abs Rel, Sq Rel, RMSE, RMSE log, d1, d2, d3.
    pub errors: [f64; 7],
}

/// The configuration of `variant`.
pub fn variant_config(options: &AblateOptions, variant: &Variant) -> Result<Config> {
    let mut c = Config::preset("quickstart")?;
    let base = Config::preset(variant.preset)?;
    c.preset = variant.preset.into();
    c.repairs = base.repairs;
    c.seed = options.seed + variant.seed_offset;
    c.data.stride = variant.stride;
    c.data.path = options.dir.join("data");
    c.run.dir = options.dir.join(variant.name);
    c.run.max_steps = options.steps;
    Ok(c)
}

fn night(e: &Evaluation) -> Option<DepthErrors> {
    let j = e.get("night")?.depth.get(PROTOCOL)?;
    Some(DepthErrors {
        abs_rel: j.abs_rel,
        sq_rel: j.sq_rel,
        rmse: j.rmse,
        rmse_log: j.rmse_log,
        a1: j.d1,
        a2: j.d2,
        a3: j.d3,
    })
}

/// What the study reports as it goes.
#[derive(Debug)]
pub enum AblateEvent<'a> {
    /// A run starts (or is skipped as finished).
    Run(&'a Variant, bool),
    /// Denoiser preparation.
    Preparing(&'a Preparation),
    /// A training event.
    Training(&'a Event<'a>),
}

/// Runs (or continues) the study and writes `<dir>/table.md`; returns its path.
pub fn ablate(
    options: &AblateOptions,
    stop: &AtomicBool,
    device: &Device,
    mut on_event: impl FnMut(AblateEvent<'_>),
) -> Result<PathBuf> {
    let first = variant_config(options, &VARIANTS[0])?;
    render_street(
        &first.data.path.join("night"),
        Condition::Night,
        options.frames,
        (first.data.width, first.data.height),
        options.seed,
        |_, _| {},
    )?;
    let mut rows = Vec::new();
    for variant in &VARIANTS {
        let config = variant_config(options, variant)?;
        let done = config.run.dir.join("done.json");
        let finished: Option<RunResult> = std::fs::read_to_string(&done)
            .ok()
            .and_then(|t| serde_json::from_str(&t).ok())
            .filter(|r: &RunResult| r.steps >= options.steps);
        on_event(AblateEvent::Run(variant, finished.is_some()));
        let result = match finished {
            Some(r) => r,
            None => {
                let resume = crate::checkpoint::latest(&config.run.dir).is_some();
                let shared = std::cell::RefCell::new(&mut on_event);
                let summary = train_session(
                    &config,
                    resume,
                    stop,
                    device,
                    |p| (shared.borrow_mut())(AblateEvent::Preparing(&p)),
                    |e| (shared.borrow_mut())(AblateEvent::Training(&e)),
                )?;
                if summary.steps < options.steps {
                    return Err(AlldayError::Invalid {
                        arg: "ablate",
                        reason: format!(
                            "run {} stopped at step {} ({:?}); run ablate again to continue",
                            variant.name, summary.steps, summary.stop
                        ),
                    });
                }
                let e = evaluate_checkpoint(
                    &config,
                    summary.last_checkpoint.as_deref(),
                    &config.data.path,
                    crate::data::Split::Test,
                    device,
                )?;
                let errors = night(&e)
                    .ok_or_else(|| AlldayError::Invalid { arg: "ablate", reason: "no night test frames".into() })?;
                let r =
                    RunResult { steps: summary.steps, minutes: summary.elapsed_s / 60.0, errors: errors.to_array() };
                std::fs::write(&done, serde_json::to_string_pretty(&r).unwrap_or_default())
                    .map_err(|source| AlldayError::Write { path: done.clone(), source })?;
                r
            }
        };
        rows.push((*variant, result));
    }
    let test = test_split(&first, &first.data.path)?;
    let constant = night(&evaluate_synth(Predictor::ConstantDepth, &first, &test, device)?)
        .ok_or_else(|| AlldayError::Invalid { arg: "ablate", reason: "no night test frames".into() })?;
    let train = open_dataset(&first, Split::Train)?;
    let prior = crate::evaluate::layout_prior(train.as_ref())?;
    let layout = night(&evaluate_synth(Predictor::LayoutPrior(&prior), &first, &test, device)?)
        .ok_or_else(|| AlldayError::Invalid { arg: "ablate", reason: "no night test frames".into() })?;
    let path = options.dir.join("table.md");
    write_report(&path, &table(options, &rows, &constant, &layout))?;
    Ok(path)
}

fn errors_of(a: &[f64; 7]) -> DepthErrors {
    DepthErrors { abs_rel: a[0], sq_rel: a[1], rmse: a[2], rmse_log: a[3], a1: a[4], a2: a[5], a3: a[6] }
}

/// The study's Markdown: the table, the budget per run, which models beat constant depth,
/// the seed spread, and which of the paper's orderings held.
pub fn table(
    options: &AblateOptions,
    rows: &[(Variant, RunResult)],
    constant: &DepthErrors,
    layout: &DepthErrors,
) -> String {
    let mut named: Vec<(&str, DepthErrors)> = rows.iter().map(|(v, r)| (v.label, errors_of(&r.errors))).collect();
    named.push(("constant depth", *constant));
    named.push(("layout prior (training truth)", *layout));
    let mut md = format!(
        "# Ablation (the paper's Table 2) on the synthetic night street\n\n\
         Trained on the night sequence only, evaluated on its night test split, {PROTOCOL} (median scaling). \
         Every run: {} steps, batch 4, 128x64, seed {} (the spread row: seed {}).\n\n{}\n",
        options.steps,
        options.seed,
        options.seed + 1,
        markdown_table(&named)
    );
    md.push_str(
        "| run | steps | training minutes | beats constant depth (Abs Rel) | beats the layout prior |\n|---|---:|---:|---|---|\n",
    );
    for (v, r) in rows {
        let yes = |reference: f64| if r.errors[0] < reference { "yes" } else { "no" };
        md.push_str(&format!(
            "| {} | {} | {:.1} | {} | {} |\n",
            v.label,
            r.steps,
            r.minutes,
            yes(constant.abs_rel),
            yes(layout.abs_rel)
        ));
    }
    let find = |name: &str| rows.iter().find(|(v, _)| v.name == name).map(|(_, r)| r.errors);
    if let (Some(a), Some(b)) = (find("full-s1"), find("full-s1-seed2")) {
        md.push_str(&format!(
            "\nSeed spread (full, stride 1, seeds {} and {}): Abs Rel {:.3} vs {:.3} (difference {:.3}), RMSE {:.3} vs {:.3}.\n",
            options.seed,
            options.seed + 1,
            a[0],
            b[0],
            (a[0] - b[0]).abs(),
            a[2],
            b[2]
        ));
    }
    md.push_str("\n## The paper's orderings (RMSE, lower is better)\n\n");
    let claims = [
        ("+ NIT beats the baseline at stride 1", "nit-s1", "baseline-s1"),
        ("denoising improves + NIT at stride 1", "nit-dn-s1", "nit-s1"),
        ("the full model beats + NIT + denoising at stride 1", "full-s1", "nit-dn-s1"),
        ("the baseline is worse at stride 2 than at stride 1", "baseline-s1", "baseline-s2"),
        ("+ NIT is better at stride 2 than at stride 1", "nit-s2", "nit-s1"),
        ("the full model is better at stride 2 than at stride 1", "full-s2", "full-s1"),
    ];
    for (claim, better, worse) in claims {
        if let (Some(b), Some(w)) = (find(better), find(worse)) {
            let held = if b[2] < w[2] { "held" } else { "did not hold" };
            md.push_str(&format!("- {claim}: **{held}** ({:.3} vs {:.3})\n", b[2], w[2]));
        }
    }
    md.push_str(&format!("\nReproduce: `allday ablate --steps {} --dir {}`\n", options.steps, options.dir.display()));
    md
}
