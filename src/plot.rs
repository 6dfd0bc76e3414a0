//! The loss curve of a run, drawn from its JSONL log as SVG: the training loss and its
//! photometric term per logged step, and the validation photometric loss per epoch.

use crate::error::{AlldayError, Result};
use plotters::prelude::*;
use std::path::Path;

/// The series of a log: (step, value) pairs per quantity.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Curves {
    /// Total training loss.
    pub loss: Vec<(f64, f64)>,
    /// Photometric training term.
    pub photometric: Vec<(f64, f64)>,
    /// Validation photometric loss.
    pub val_photometric: Vec<(f64, f64)>,
}

/// Reads the series of a run's `log.jsonl` (non-finite values are left out).
pub fn read_curves(log: &Path) -> Result<Curves> {
    let text = std::fs::read_to_string(log).map_err(|source| AlldayError::Read { path: log.to_path_buf(), source })?;
    let mut c = Curves::default();
    for (i, line) in text.lines().enumerate() {
        let v: serde_json::Value = serde_json::from_str(line).map_err(|e| AlldayError::Log {
            path: log.to_path_buf(),
            line: i + 1,
            reason: e.to_string(),
        })?;
        let Some(step) = v.get("step").and_then(|s| s.as_f64()) else { continue };
        let push = |key: &str, into: &mut Vec<(f64, f64)>| {
            if let Some(x) = v.get(key).and_then(|x| x.as_f64()).filter(|x| x.is_finite()) {
                into.push((step, x));
            }
        };
        push("loss", &mut c.loss);
        push("photometric", &mut c.photometric);
        push("val_photometric", &mut c.val_photometric);
    }
    Ok(c)
}

/// Draws `log`'s curves into the SVG file `out`.
pub fn loss_curve(log: &Path, out: &Path) -> Result<()> {
    let curves = read_curves(log)?;
    let err = |e: &dyn std::fmt::Display| AlldayError::Plot { path: out.to_path_buf(), reason: e.to_string() };
    let all = curves.loss.iter().chain(&curves.photometric).chain(&curves.val_photometric);
    let (mut x1, mut y0, mut y1) = (1.0f64, f64::INFINITY, f64::NEG_INFINITY);
    for &(x, y) in all {
        x1 = x1.max(x);
        y0 = y0.min(y);
        y1 = y1.max(y);
    }
    if !y0.is_finite() {
        (y0, y1) = (0.0, 1.0);
    }
    let pad = ((y1 - y0) * 0.05).max(1e-4);
    let root = SVGBackend::new(out, (800, 450)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| err(&e))?;
    let mut chart = ChartBuilder::on(&root)
        .caption("loss", ("sans-serif", 20))
        .margin(12)
        .x_label_area_size(36)
        .y_label_area_size(60)
        .build_cartesian_2d(0.0..x1, (y0 - pad)..(y1 + pad))
        .map_err(|e| err(&e))?;
    chart.configure_mesh().x_desc("step").y_desc("loss").draw().map_err(|e| err(&e))?;
    let series = [
        ("training loss", &curves.loss, RGBColor(31, 119, 180)),
        ("training photometric", &curves.photometric, RGBColor(255, 127, 14)),
        ("validation photometric", &curves.val_photometric, RGBColor(44, 160, 44)),
    ];
    for (name, points, colour) in series {
        if points.is_empty() {
            continue;
        }
        chart
            .draw_series(LineSeries::new(points.iter().copied(), colour.stroke_width(2)))
            .map_err(|e| err(&e))?
            .label(name)
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], colour.stroke_width(2)));
    }
    chart.configure_series_labels().background_style(WHITE.mix(0.8)).border_style(BLACK).draw().map_err(|e| err(&e))?;
    root.present().map_err(|e| err(&e))?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_bad_log_line_is_named_by_file_and_line_and_a_missing_log_is_a_read_error() {
        let scratch = tempfile::Builder::new().prefix("allday-plot-").tempdir().unwrap();
        let dir = scratch.path().to_path_buf();
        std::fs::create_dir_all(&dir).unwrap();
        let log = dir.join("log.jsonl");
        std::fs::write(&log, "{\"step\": 1, \"loss\": 0.5}\n{\"step\": 2, \"loss\"\n").unwrap();
        match read_curves(&log) {
            Err(AlldayError::Log { path, line: 2, .. }) => assert_eq!(path, log),
            other => panic!("{other:?}"),
        }
        match read_curves(&dir.join("none.jsonl")) {
            Err(AlldayError::Read { source, .. }) => assert_eq!(source.kind(), std::io::ErrorKind::NotFound),
            other => panic!("{other:?}"),
        }
        std::fs::write(&log, "{\"step\": 1, \"loss\": 0.5}\n").unwrap();
        match loss_curve(&log, &dir.join("no-such-folder").join("loss.svg")) {
            Err(AlldayError::Plot { .. }) => {}
            other => panic!("{other:?}"),
        }
    }
}
