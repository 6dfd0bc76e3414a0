//! Pieces shared by `quickstart` and `ablate`: rendering a synthetic street once per
//! condition, evaluating checkpoints, side-by-side images, and a Markdown-to-HTML copy of
//! a report.

use crate::config::Config;
use crate::data::{Dataset, Frame, Split, SynthDataset};
use crate::error::{AlldayError, Result};
use crate::evaluate::{Evaluation, Predictor, evaluate_synth};
use crate::predict::{Colormap, colorize_inverse_depth};
use crate::session::offsets;
use crate::train::Trainer;
use allday_denoise::ImageTensors;
use allday_synth::{Condition, Sequence, SynthConfig};
use candle_core::Device;
use image::RgbImage;
use std::path::{Path, PathBuf};

fn write_error(path: &Path, source: std::io::Error) -> AlldayError {
    AlldayError::Write { path: path.to_path_buf(), source }
}

/// Renders the street of `seed` under `condition` into `dir` unless a complete sequence
/// is there already (its `sequence.toml` is written last).
pub fn render_street(
    dir: &Path,
    condition: Condition,
    frames: usize,
    (width, height): (usize, usize),
    seed: u64,
    progress: impl FnMut(usize, usize),
) -> Result<()> {
    let header = dir.join("sequence.toml");
    if header.is_file() && dir.join("splits").join("test.txt").is_file() {
        // A street rendered at another size is not silently reused (nor overwritten).
        let (k, _) = crate::data::read_synth_header(&header)?;
        if (k.width, k.height) != (width, height) {
            return Err(AlldayError::Invalid {
                arg: "dir",
                reason: format!(
                    "{} holds a street rendered at {}x{}, this run renders {width}x{height}: use another folder",
                    dir.display(),
                    k.width,
                    k.height
                ),
            });
        }
        return Ok(());
    }
    let mut config = SynthConfig { condition, width, height, frames, seed, ..Default::default() };
    // A short street (a few hundred frames, ~150 m): 4 m gaps between the splits instead of
    // 30 m, which would swallow the validation part.
    config.split.gap_m = 4.0;
    let sequence = Sequence::new(&config)?;
    allday_synth::write::write_sequence(&sequence, dir, progress)?;
    Ok(())
}

/// Evaluates the networks of checkpoint `checkpoint` (or, with None, the untrained
/// networks of `config.seed`) on `split` under `data_root`.
pub fn evaluate_checkpoint(
    config: &Config,
    checkpoint: Option<&Path>,
    data_root: &Path,
    split: Split,
    device: &Device,
) -> Result<Evaluation> {
    let trainer = Trainer::new(config, device)?;
    if let Some(dir) = checkpoint {
        crate::checkpoint::load_networks(dir, &trainer.depth, &trainer.motion)?;
    }
    let data = SynthDataset::open(data_root, split, 1, &offsets(config), config.data.width, config.data.height)?;
    evaluate_synth(Predictor::Networks { depth: &trainer.depth, motion: &trainer.motion }, config, &data, device)
}

/// The synthetic test split under `data_root` at `config`'s resolution.
pub fn test_split(config: &Config, data_root: &Path) -> Result<SynthDataset> {
    Ok(SynthDataset::open(data_root, Split::Test, 1, &offsets(config), config.data.width, config.data.height)?)
}

/// Abs Rel of `condition` under `protocol` in `e`.
pub fn abs_rel(e: &Evaluation, condition: &str, protocol: &str) -> Option<f64> {
    Some(e.get(condition)?.depth.get(protocol)?.abs_rel)
}

fn frame_image(f: &Frame) -> RgbImage {
    RgbImage::from_fn(f.width as u32, f.height as u32, |x, y| {
        let p = f.pixels[y as usize * f.width + x as usize];
        image::Rgb(p.map(|v| (v.clamp(0.0, 1.0) * 255.0).round() as u8))
    })
}

/// Input | predicted depth | true depth (magma of the inverse depth, each normalised at
/// its own 95th percentile) for test sample `index`, enlarged `zoom` times.
pub fn depth_strip(
    depth_net: &allday_nets::DepthNet,
    config: &Config,
    test: &SynthDataset,
    index: usize,
    zoom: u32,
    device: &Device,
) -> Result<RgbImage> {
    let sample = test.sample(index)?;
    let frame = &sample.frames[0];
    let (w, h) = (frame.width, frame.height);
    let pred = crate::run::predict_depth(depth_net, &frame.to_tensor(device)?, config)?;
    let pred = pred.flatten_all()?.to_vec1::<f32>()?;
    let truth = test.truth(index)?.depth;
    let size_err = || AlldayError::Invalid { arg: "index", reason: "prediction and truth differ in size".into() };
    let parts = [
        frame_image(frame),
        colorize_inverse_depth(&pred, w, h, Colormap::Magma).ok_or_else(size_err)?,
        colorize_inverse_depth(&truth, w, h, Colormap::Magma).ok_or_else(size_err)?,
    ];
    let mut strip = RgbImage::new(3 * w as u32 * zoom, h as u32 * zoom);
    for (i, part) in parts.iter().enumerate() {
        let big = image::imageops::resize(part, w as u32 * zoom, h as u32 * zoom, image::imageops::FilterType::Nearest);
        image::imageops::replace(&mut strip, &big, (i as u32 * w as u32 * zoom) as i64, 0);
    }
    Ok(strip)
}

/// The first test sample of `condition`, if any.
pub fn first_of(test: &SynthDataset, condition: &str) -> Option<usize> {
    (0..test.len()).find(|&i| test.condition(i).is_ok_and(|c| c == condition))
}

/// Writes `markdown` to `path` and an HTML rendering of it beside it.
pub fn write_report(path: &Path, markdown: &str) -> Result<PathBuf> {
    std::fs::write(path, markdown).map_err(|e| write_error(path, e))?;
    let html_path = path.with_extension("html");
    std::fs::write(&html_path, markdown_to_html(markdown)).map_err(|e| write_error(&html_path, e))?;
    Ok(html_path)
}

/// The reports' Markdown (CommonMark with pipe tables) as a standalone HTML page.
pub fn markdown_to_html(markdown: &str) -> String {
    let mut html = String::from(
        "<!doctype html>\n<html><head><meta charset=\"utf-8\"><title>allday report</title><style>\
         body{font-family:sans-serif;max-width:60em;margin:2em auto;padding:0 1em}\
         table{border-collapse:collapse;margin:1em 0}td,th{border:1px solid #bbb;padding:.2em .5em;text-align:right}\
         td:first-child,th:first-child{text-align:left}img{max-width:100%;image-rendering:pixelated}\
         pre{background:#f4f4f4;padding:.5em}</style></head><body>\n",
    );
    let parser = pulldown_cmark::Parser::new_ext(markdown, pulldown_cmark::Options::ENABLE_TABLES);
    pulldown_cmark::html::push_html(&mut html, parser);
    html.push_str("</body></html>\n");
    html
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn reports_convert_tables_images_and_headings() {
        let html = markdown_to_html(
            "# Title\n\n| a | b |\n|---|---:|\n| x & y | 1.0 |\n\n![depth](night.png)\n- **one**\n- `two`\n",
        );
        assert!(html.contains("<h1>Title</h1>"), "{html}");
        assert!(html.contains("<th>a</th>") && html.contains(">b</th>"), "{html}");
        assert!(html.contains("<td>x &amp; y</td>") && html.contains(">1.0</td>"), "{html}");
        assert!(!html.contains("---"), "{html}");
        assert!(html.contains("<img src=\"night.png\" alt=\"depth\""), "{html}");
        assert!(html.contains("<li><strong>one</strong></li>") && html.contains("<li><code>two</code></li>"), "{html}");
        assert!(html.starts_with("<!doctype html>") && html.ends_with("</body></html>\n"));
    }

    #[test]
    fn a_street_of_another_size_is_refused_not_reused() {
        let scratch = tempfile::Builder::new().prefix("allday-study-street-").tempdir().unwrap();
        let dir = scratch.path().join("night");
        render_street(&dir, Condition::Night, 80, (32, 16), 3, |_, _| {}).unwrap();
        let before = std::fs::read_to_string(dir.join("sequence.toml")).unwrap();
        render_street(&dir, Condition::Night, 80, (32, 16), 3, |_, _| {}).unwrap();
        let err = render_street(&dir, Condition::Night, 80, (64, 32), 3, |_, _| {}).unwrap_err().to_string();
        assert!(err.contains("rendered at 32x16") && err.contains("renders 64x32"), "{err}");
        assert_eq!(std::fs::read_to_string(dir.join("sequence.toml")).unwrap(), before);
    }
}
