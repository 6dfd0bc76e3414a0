//! `allday ablate`: the paper's Table 2 on the synthetic benchmark — trained on the night
//! street, evaluated on its night test split at tau = 30 m — for the baseline, the
//! baseline with NIT, with NIT and denoising, and the full model at stride 1, and the
//! baseline, the baseline with NIT and the full model at stride 2, every run with the same
//! step budget and seed; the baseline and the full model again with a second seed for the
//! seed-to-seed spread; and the all-day claim: the baseline and the full model trained on
//! day and night frames together, evaluated on each. Every run's heads are scored against
//! the synthetic truth. Every run uses the quick-start preset's settings and is judged,
//! as the quick-start is, by the mean of its weights over its second half. Runs are
//! resumable and finished ones are skipped, so an interrupted study continues where it
//! stopped.

use super::study::{evaluate_checkpoint, render_street, test_split, write_report};
use crate::config::Config;
use crate::error::{AlldayError, Result};
use crate::evaluate::{Evaluation, HeadMetrics, Predictor, evaluate_synth};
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
    /// Frames rendered per condition.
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
    /// Trained on day and night frames (the all-day claim); otherwise on night frames.
    pub all_day: bool,
}

/// Table 2's rows, the seed repeats, then the all-day pair.
pub const VARIANTS: [Variant; 11] = [
    Variant {
        label: "baseline, stride 1",
        name: "baseline-s1",
        preset: "baseline",
        stride: 1,
        seed_offset: 0,
        all_day: false,
    },
    Variant { label: "+ NIT, stride 1", name: "nit-s1", preset: "nit", stride: 1, seed_offset: 0, all_day: false },
    Variant {
        label: "+ NIT + denoising, stride 1",
        name: "nit-dn-s1",
        preset: "nit-dn",
        stride: 1,
        seed_offset: 0,
        all_day: false,
    },
    Variant { label: "full, stride 1", name: "full-s1", preset: "full", stride: 1, seed_offset: 0, all_day: false },
    Variant {
        label: "baseline, stride 2",
        name: "baseline-s2",
        preset: "baseline",
        stride: 2,
        seed_offset: 0,
        all_day: false,
    },
    Variant { label: "+ NIT, stride 2", name: "nit-s2", preset: "nit", stride: 2, seed_offset: 0, all_day: false },
    Variant { label: "full, stride 2", name: "full-s2", preset: "full", stride: 2, seed_offset: 0, all_day: false },
    Variant {
        label: "baseline, stride 1, second seed",
        name: "baseline-s1-seed2",
        preset: "baseline",
        stride: 1,
        seed_offset: 1,
        all_day: false,
    },
    Variant {
        label: "full, stride 1, second seed",
        name: "full-s1-seed2",
        preset: "full",
        stride: 1,
        seed_offset: 1,
        all_day: false,
    },
    Variant {
        label: "baseline, day + night",
        name: "baseline-all-day",
        preset: "baseline",
        stride: 1,
        seed_offset: 0,
        all_day: true,
    },
    Variant {
        label: "full, day + night",
        name: "full-all-day",
        preset: "full",
        stride: 1,
        seed_offset: 0,
        all_day: true,
    },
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
    /// The heads against truth on the night test split.
    pub heads: Option<HeadMetrics>,
    /// All-day runs: the day test split's errors and heads.
    pub day: Option<([f64; 7], Option<HeadMetrics>)>,
}

/// The configuration of `variant`.
pub fn variant_config(options: &AblateOptions, variant: &Variant) -> Result<Config> {
    let mut c = Config::preset("quickstart")?;
    let base = Config::preset(variant.preset)?;
    c.preset = variant.preset.into();
    c.repairs = base.repairs;
    c.seed = options.seed + variant.seed_offset;
    c.data.stride = variant.stride;
    // One folder holds the night street and its day twin (one seed); the night-only runs
    // read its night sequence alone.
    let data = options.dir.join("data");
    c.data.path = if variant.all_day { data } else { data.join("night") };
    c.run.dir = options.dir.join(variant.name);
    c.run.max_steps = options.steps;
    // Judged as the quick-start is: the mean of the weights over the second half.
    c.run.average_from = ((options.steps as f64 * super::quickstart::AVERAGE_POINT) as usize).max(1);
    Ok(c)
}

fn errors_in(e: &Evaluation, condition: &str) -> Option<DepthErrors> {
    let j = e.get(condition)?.depth.get(PROTOCOL)?;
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

fn night(e: &Evaluation) -> Result<DepthErrors> {
    errors_in(e, "night").ok_or_else(|| AlldayError::Invalid { arg: "ablate", reason: "no night test frames".into() })
}

/// Constant depth and the layout prior on the test split of `config`'s data.
fn references(config: &Config, device: &Device) -> Result<(Evaluation, Evaluation)> {
    let test = test_split(config, &config.data.path)?;
    let constant = evaluate_synth(Predictor::ConstantDepth, config, &test, device)?;
    let train = open_dataset(config, Split::Train)?;
    let prior = crate::evaluate::layout_prior(train.as_ref())?;
    Ok((constant, evaluate_synth(Predictor::LayoutPrior(&prior), config, &test, device)?))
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
    let all_day = variant_config(options, &VARIANTS[VARIANTS.len() - 1])?;
    let size = (first.data.width, first.data.height);
    for (name, condition) in [("night", Condition::Night), ("day", Condition::Day)] {
        render_street(&all_day.data.path.join(name), condition, options.frames, size, options.seed, |_, _| {})?;
    }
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
                    summary.average.as_deref().or(summary.last_checkpoint.as_deref()),
                    &config.data.path,
                    crate::data::Split::Test,
                    device,
                )?;
                let heads = |c: &str| e.get(c).and_then(|r| r.heads);
                let day = if variant.all_day {
                    let d = errors_in(&e, "day").ok_or_else(|| AlldayError::Invalid {
                        arg: "ablate",
                        reason: format!("no day test frames in {}", config.data.path.display()),
                    })?;
                    Some((d.to_array(), heads("day")))
                } else {
                    None
                };
                let r = RunResult {
                    steps: summary.steps,
                    minutes: summary.elapsed_s / 60.0,
                    errors: night(&e)?.to_array(),
                    heads: heads("night"),
                    day,
                };
                std::fs::write(&done, serde_json::to_string_pretty(&r).unwrap_or_default())
                    .map_err(|source| AlldayError::Write { path: done.clone(), source })?;
                r
            }
        };
        rows.push((*variant, result));
    }
    let (constant, layout) = references(&first, device)?;
    let night_refs = References { constant: night(&constant)?, layout: night(&layout)? };
    let (constant, layout) = references(&all_day, device)?;
    let day = |e: &Evaluation| {
        errors_in(e, "day").ok_or_else(|| AlldayError::Invalid { arg: "ablate", reason: "no day test frames".into() })
    };
    let all_day_refs = [
        References { constant: day(&constant)?, layout: day(&layout)? },
        References { constant: night(&constant)?, layout: night(&layout)? },
    ];
    let path = options.dir.join("table.md");
    write_report(&path, &table(options, &rows, &night_refs, &all_day_refs))?;
    Ok(path)
}

fn errors_of(a: &[f64; 7]) -> DepthErrors {
    DepthErrors { abs_rel: a[0], sq_rel: a[1], rmse: a[2], rmse_log: a[3], a1: a[4], a2: a[5], a3: a[6] }
}

/// Constant depth and the layout prior on one test split.
#[derive(Clone, Copy, Debug)]
pub struct References {
    /// One depth for every pixel (median-scaled).
    pub constant: DepthErrors,
    /// The per-pixel median of the training split's true depth.
    pub layout: DepthErrors,
}

/// The spread between two seeds of one variant must be at most this share of the
/// baseline-to-full difference (issue 22) for the table to separate the variants.
pub const SPREAD_SHARE: f64 = 1.0 / 3.0;

fn heads_row(label: &str, h: Option<&HeadMetrics>) -> String {
    let f = |v: Option<f64>, digits: usize| v.map_or("–".to_string(), |v| format!("{v:.digits$}"));
    let h = h.copied().unwrap_or_default();
    format!(
        "| {label} | {} | {} | {} | {} | {} |\n",
        f(h.lighting_pearson, 3),
        f(h.moving_auroc, 3),
        f(h.rigid_epe, 2),
        f(h.ate.map(|a| a.t_mean), 3),
        f(h.ate_no_motion.map(|a| a.t_mean), 3)
    )
}

const HEADS_HEADER: &str = "| run | r(C, C*) | AUROC moving | rigid EPE (px) | ATE (m) | ATE, no motion (m) |\n|---|---:|---:|---:|---:|---:|\n";

/// The study's Markdown: Table 2 on the night street with the references, the budget per
/// run, the heads against truth, the seed spreads, which of the paper's orderings held,
/// and the all-day claim. `night` holds the night street's references, `all_day` the
/// day and the night ones of the day + night data.
pub fn table(
    options: &AblateOptions,
    rows: &[(Variant, RunResult)],
    night: &References,
    all_day: &[References; 2],
) -> String {
    let table2: Vec<_> = rows.iter().filter(|(v, _)| !v.all_day).collect();
    let mut named: Vec<(&str, DepthErrors)> = table2.iter().map(|(v, r)| (v.label, errors_of(&r.errors))).collect();
    named.push(("constant depth", night.constant));
    named.push(("layout prior (training truth)", night.layout));
    let mut md = format!(
        "# Ablation (the paper's Table 2) on the synthetic night street\n\n\
         Trained on the night sequence only, evaluated on its night test split, {PROTOCOL} (median scaling). \
         Every run: {} steps, batch 4, 128x64, the quick-start preset's settings, seed {} (the second-seed rows: seed {}); \
         each judged as the mean of its weights over its second half (every 10 steps), as the quick-start is.\n\n{}\n",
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
        let (constant, layout) =
            if v.all_day { (all_day[1].constant, all_day[1].layout) } else { (night.constant, night.layout) };
        md.push_str(&format!(
            "| {} | {} | {:.1} | {} | {} |\n",
            v.label,
            r.steps,
            r.minutes,
            yes(constant.abs_rel),
            yes(layout.abs_rel)
        ));
    }
    md.push_str(
        "\n(All-day rows: judged on their night test split.)\n\nThe heads against truth, night test split:\n\n",
    );
    md.push_str(HEADS_HEADER);
    for (v, r) in rows {
        md.push_str(&heads_row(v.label, r.heads.as_ref()));
    }
    let find = |name: &str| rows.iter().find(|(v, _)| v.name == name).map(|(_, r)| r);
    let errors = |name: &str| find(name).map(|r| r.errors);
    md.push_str("\n## Seed spread\n\n");
    let difference = match (errors("baseline-s1"), errors("full-s1")) {
        (Some(b), Some(f)) => Some((b[0] - f[0]).abs()),
        _ => None,
    };
    for (what, a, b) in [("baseline", "baseline-s1", "baseline-s1-seed2"), ("full", "full-s1", "full-s1-seed2")] {
        if let (Some(a), Some(b)) = (errors(a), errors(b)) {
            let spread = (a[0] - b[0]).abs();
            let verdict = difference.map_or(String::new(), |d| {
                let held = if spread <= SPREAD_SHARE * d { "held" } else { "did not hold" };
                format!("; at most a third of the baseline-to-full difference ({d:.3}): **{held}**")
            });
            md.push_str(&format!(
                "- {what}, stride 1, seeds {} and {}: Abs Rel {:.3} vs {:.3} (spread {spread:.3}), RMSE {:.3} vs {:.3}{verdict}\n",
                options.seed,
                options.seed + 1,
                a[0],
                b[0],
                a[2],
                b[2]
            ));
        }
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
        if let (Some(b), Some(w)) = (errors(better), errors(worse)) {
            let held = if b[2] < w[2] { "held" } else { "did not hold" };
            md.push_str(&format!("- {claim}: **{held}** ({:.3} vs {:.3})\n", b[2], w[2]));
        }
    }
    md.push_str(&all_day_section(rows, all_day));
    md.push_str(&format!("\nReproduce: `allday ablate --steps {} --dir {}`\n", options.steps, options.dir.display()));
    md
}

/// The all-day claim: trained on day and night frames together, the full model's night
/// error close to its day error and the baseline's clearly worse at night.
fn all_day_section(rows: &[(Variant, RunResult)], refs: &[References; 2]) -> String {
    let runs: Vec<(&Variant, [f64; 7], &RunResult)> =
        rows.iter().filter_map(|(v, r)| Some((v, r.day.as_ref()?.0, r))).collect();
    if runs.is_empty() {
        return String::new();
    }
    let mut md = String::from(
        "\n## The all-day claim (trained on day + night)\n\n\
         | model | day Abs Rel | night Abs Rel | day RMSE | night RMSE | night / day RMSE |\n|---|---:|---:|---:|---:|---:|\n",
    );
    for (v, day, r) in &runs {
        md.push_str(&format!(
            "| {} | {:.3} | {:.3} | {:.3} | {:.3} | {:.2} |\n",
            v.label,
            day[0],
            r.errors[0],
            day[2],
            r.errors[2],
            r.errors[2] / day[2]
        ));
    }
    for (label, d, n) in [
        ("constant depth", &refs[0].constant, &refs[1].constant),
        ("layout prior (training truth)", &refs[0].layout, &refs[1].layout),
    ] {
        md.push_str(&format!(
            "| {label} | {:.3} | {:.3} | {:.3} | {:.3} | {:.2} |\n",
            d.abs_rel,
            n.abs_rel,
            d.rmse,
            n.rmse,
            n.rmse / d.rmse
        ));
    }
    let ratio = |name: &str| runs.iter().find(|(v, ..)| v.name == name).map(|(_, day, r)| r.errors[2] / day[2]);
    if let Some(full) = ratio("full-all-day") {
        let held = if full <= 1.1 { "held" } else { "did not hold" };
        md.push_str(&format!(
            "\n- the full model's night error is close to its day error (night RMSE within 10 % of day): **{held}** ({full:.2})\n"
        ));
        if let Some(base) = ratio("baseline-all-day") {
            let held = if base > full { "held" } else { "did not hold" };
            md.push_str(&format!(
                "- the baseline loses more at night than the full model (night / day RMSE): **{held}** ({base:.2} vs {full:.2})\n"
            ));
        }
    }
    md.push_str("\nThe heads against truth, day test split:\n\n");
    md.push_str(HEADS_HEADER);
    for (v, _, r) in &runs {
        md.push_str(&heads_row(v.label, r.day.as_ref().and_then(|d| d.1.as_ref())));
    }
    md
}

#[cfg(test)]
mod tests {
    use super::*;

    fn errors(abs_rel: f64, rmse: f64) -> [f64; 7] {
        [abs_rel, 1.0, rmse, 0.5, 0.5, 0.7, 0.9]
    }

    fn run(abs_rel: f64, rmse: f64, day: Option<(f64, f64)>) -> RunResult {
        RunResult {
            steps: 10,
            minutes: 1.0,
            errors: errors(abs_rel, rmse),
            heads: None,
            day: day.map(|(a, r)| (errors(a, r), None)),
        }
    }

    fn variant(name: &str) -> Variant {
        *VARIANTS.iter().find(|v| v.name == name).unwrap()
    }

    #[test]
    fn the_table_judges_the_seed_spread_and_the_all_day_claim_from_the_numbers() {
        let reference = References { constant: errors_of(&errors(0.6, 8.0)), layout: errors_of(&errors(0.2, 4.0)) };
        let options = AblateOptions::default();
        // Baseline-to-full difference 0.30: the baseline's spread 0.05 passes, the full
        // model's 0.12 does not (more than 0.10).
        let rows = vec![
            (variant("baseline-s1"), run(0.60, 9.0, None)),
            (variant("full-s1"), run(0.30, 5.0, None)),
            (variant("baseline-s1-seed2"), run(0.65, 9.5, None)),
            (variant("full-s1-seed2"), run(0.42, 6.0, None)),
            // Night / day RMSE: the full model 5.2 / 5.0 = 1.04, the baseline 9 / 6 = 1.5.
            (variant("baseline-all-day"), run(0.7, 9.0, Some((0.4, 6.0)))),
            (variant("full-all-day"), run(0.3, 5.2, Some((0.3, 5.0)))),
        ];
        let md = table(&options, &rows, &reference, &[reference, reference]);
        assert!(md.contains("spread 0.050") && md.contains("spread 0.120"), "{md}");
        let verdicts: Vec<&str> = md.lines().filter(|l| l.contains("a third of")).collect();
        assert!(verdicts[0].ends_with("**held**") && verdicts[1].ends_with("**did not hold**"), "{verdicts:?}");
        assert!(md.contains("within 10 % of day): **held** (1.04)"), "{md}");
        assert!(md.contains("than the full model (night / day RMSE): **held** (1.50 vs 1.04)"), "{md}");
        // The all-day runs are not rows of Table 2.
        let table2 = md.split("| run | steps").next().unwrap();
        assert!(!table2.contains("day + night"));
        // A full model that loses as much at night as the baseline fails both claims.
        let mut worse = rows.clone();
        worse[5].1 = run(0.5, 9.0, Some((0.3, 6.0)));
        let md = table(&options, &worse, &reference, &[reference, reference]);
        assert!(md.contains("within 10 % of day): **did not hold** (1.50)"), "{md}");
        assert!(md.contains("**did not hold** (1.50 vs 1.50)"), "{md}");
    }
}
