//! A top-down trajectory plot (ground truth and predictions), as the paper's pose figure,
//! written as SVG and PNG.

use crate::error::{EvalError, Result};
use plotters::coord::Shift;
use plotters::prelude::*;
use std::path::Path;

/// One trajectory to draw: a name and its (x, y) points, metres.
pub type Track<'a> = (&'a str, &'a [(f64, f64)]);

/// Draws the chart; without `text` (the bitmap backend has no font renderer here) the
/// caption, tick labels and legend are left out.
fn draw<DB: DrawingBackend>(
    root: DrawingArea<DB, Shift>,
    title: &str,
    tracks: &[Track<'_>],
    text: bool,
) -> std::result::Result<(), String>
where
    DB::ErrorType: 'static,
{
    root.fill(&WHITE).map_err(|e| e.to_string())?;
    let (mut x0, mut x1, mut y0, mut y1) = (f64::INFINITY, f64::NEG_INFINITY, f64::INFINITY, f64::NEG_INFINITY);
    for (_, pts) in tracks {
        for &(x, y) in *pts {
            x0 = x0.min(x);
            x1 = x1.max(x);
            y0 = y0.min(y);
            y1 = y1.max(y);
        }
    }
    // Equal scales on both axes, with a margin.
    let span = (x1 - x0).max(y1 - y0).max(1e-3) * 1.1;
    let (cx, cy) = ((x0 + x1) / 2.0, (y0 + y1) / 2.0);
    let mut builder = ChartBuilder::on(&root);
    builder.margin(12);
    if text {
        builder.caption(title, ("sans-serif", 20)).x_label_area_size(36).y_label_area_size(56);
    }
    let mut chart = builder
        .build_cartesian_2d(cx - span / 2.0..cx + span / 2.0, cy - span / 2.0..cy + span / 2.0)
        .map_err(|e| e.to_string())?;
    let mut mesh = chart.configure_mesh();
    if text {
        mesh.x_desc("east (m)").y_desc("north (m)");
    } else {
        mesh.x_labels(0).y_labels(0);
    }
    mesh.draw().map_err(|e| e.to_string())?;
    for (i, (name, pts)) in tracks.iter().enumerate() {
        let c = colorous::CATEGORY10[i % 10];
        let colour = RGBColor(c.r, c.g, c.b);
        chart
            .draw_series(LineSeries::new(pts.iter().copied(), colour.stroke_width(2)))
            .map_err(|e| e.to_string())?
            .label(*name)
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], colour.stroke_width(2)));
    }
    if text {
        chart
            .configure_series_labels()
            .background_style(WHITE.mix(0.8))
            .border_style(BLACK)
            .draw()
            .map_err(|e| e.to_string())?;
    }
    root.present().map_err(|e| e.to_string())
}

/// Draws `tracks` into `<stem>.svg` and `<stem>.png` (800 x 800; the PNG without text,
/// colours in the order of `tracks`: Tableau 10 blue, orange, green, ...).
pub fn plot_trajectories(stem: &Path, title: &str, tracks: &[Track<'_>]) -> Result<()> {
    if tracks.iter().all(|(_, p)| p.is_empty())
        || tracks.iter().any(|(_, p)| p.iter().any(|(x, y)| !(x.is_finite() && y.is_finite())))
    {
        return Err(EvalError::invalid("tracks", "need finite points in at least one track"));
    }
    let fail = |path: &Path, e: String| EvalError::invalid("stem", format!("{}: {e}", path.display()));
    let svg = stem.with_extension("svg");
    draw(SVGBackend::new(&svg, (800, 800)).into_drawing_area(), title, tracks, true).map_err(|e| fail(&svg, e))?;
    let mut buffer = vec![0u8; 800 * 800 * 3];
    draw(BitMapBackend::with_buffer(&mut buffer, (800, 800)).into_drawing_area(), title, tracks, false)
        .map_err(|e| fail(stem, e))?;
    let png = stem.with_extension("png");
    image::save_buffer_with_format(&png, &buffer, 800, 800, image::ColorType::Rgb8, image::ImageFormat::Png)
        .map_err(|e| fail(&png, e.to_string()))
}
