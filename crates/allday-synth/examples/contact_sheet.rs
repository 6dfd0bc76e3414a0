//! Renders the contact sheet of one street by day, at dusk and at night: the camera image,
//! depth, forward flow, moving-object mask and the lighting change C*_img per condition.
//!
//! `cargo run --release -p allday-synth --example contact_sheet -- [out.png] [seed] [frame]`

use allday_synth::{Condition, Frame, Sequence, SynthConfig};
use image::{Rgb, RgbImage};

fn rgb_tile(frame: &Frame) -> RgbImage {
    let p = &frame.rgb;
    RgbImage::from_fn(p.width as u32, p.height as u32, |x, y| {
        Rgb(p.at(x as usize, y as usize).map(|v| (v.clamp(0.0, 1.0) * 255.0 + 0.5) as u8))
    })
}

fn depth_tile(frame: &Frame) -> RgbImage {
    let d = &frame.depth;
    RgbImage::from_fn(d.width as u32, d.height as u32, |x, y| {
        let z = d.at(x as usize, y as usize);
        if z <= 0.0 {
            return Rgb([0, 0, 0]);
        }
        // Inverse depth from 1 m (bright) to 80 m (dark), as depth papers show it.
        let t = ((1.0 / z as f64 - 1.0 / 80.0) / (1.0 - 1.0 / 80.0)).clamp(0.0, 1.0).powf(0.5);
        let c = colorous::MAGMA.eval_continuous(t);
        Rgb([c.r, c.g, c.b])
    })
}

fn flow_tile(frame: &Frame) -> RgbImage {
    let f = &frame.flow;
    let wheel = allday_flow::color_wheel();
    // Saturate at the 95th percentile of the magnitudes, so the motion field reads.
    let mut magnitudes: Vec<f64> =
        f.data.iter().filter(|v| v[0].is_finite()).map(|v| v[0].hypot(v[1]) as f64).collect();
    magnitudes.sort_by(f64::total_cmp);
    let max = magnitudes.get(magnitudes.len() * 95 / 100).copied().unwrap_or(1.0).max(0.5);
    RgbImage::from_fn(f.width as u32, f.height as u32, |x, y| {
        let [u, v] = f.at(x as usize, y as usize);
        Rgb(allday_flow::flow_color(u as f64, v as f64, max, &wheel))
    })
}

fn mask_tile(frame: &Frame) -> RgbImage {
    let m = &frame.moving;
    RgbImage::from_fn(m.width as u32, m.height as u32, |x, y| {
        let status = frame.status.at(x as usize, y as usize);
        if m.at(x as usize, y as usize) {
            Rgb([255, 80, 40])
        } else if status & allday_synth::status::OCCLUDED != 0 {
            Rgb([90, 90, 220])
        } else {
            Rgb([24, 24, 24])
        }
    })
}

fn lighting_tile(frame: &Frame) -> RgbImage {
    let c = &frame.lighting_image;
    RgbImage::from_fn(c.width as u32, c.height as u32, |x, y| {
        let v = c.at(x as usize, y as usize);
        let mean = (v[0] + v[1] + v[2]) / 3.0;
        if !mean.is_finite() {
            return Rgb([0, 0, 0]);
        }
        // log2 C* in [-0.5, 0.5] on a diverging map: blue = darker than next frame, red = brighter.
        let t = (mean.log2() as f64 / 1.0 + 0.5).clamp(0.0, 1.0);
        let col = colorous::RED_BLUE.eval_continuous(1.0 - t);
        Rgb([col.r, col.g, col.b])
    })
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().collect();
    let out = args.get(1).cloned().unwrap_or_else(|| "docs/images/synth-contact-sheet.png".into());
    let seed: u64 = args.get(2).map_or(Ok(7), |s| s.parse())?;
    let index: usize = args.get(3).map_or(Ok(48), |s| s.parse())?;
    if std::env::var_os("SCAN").is_some() {
        // Lists candidate frames: speed and moving-car pixels, to pick an informative one.
        let config = SynthConfig { seed, width: 160, height: 96, frames: index + 1, ..Default::default() };
        for f in Sequence::new(&config)?.frames() {
            let moving = f.moving.data.iter().filter(|m| **m).count();
            println!("{} speed {:.1} moving {moving}", f.index, f.speed);
        }
        return Ok(());
    }
    let (w, h) = (320u32, 192u32);
    let columns = 5u32;
    let gap = 4u32;
    let mut sheet = RgbImage::from_pixel(columns * (w + gap) - gap, 3 * (h + gap) - gap, Rgb([255, 255, 255]));
    for (row, condition) in Condition::ALL.into_iter().enumerate() {
        let config = SynthConfig {
            seed,
            condition,
            width: w as usize,
            height: h as usize,
            frames: index + 1,
            motion_blur: allday_synth::config::BlurConfig { enabled: true, ..Default::default() },
            ..Default::default()
        };
        let sequence = Sequence::new(&config)?;
        let frame = sequence.frames().last().ok_or("no frames")?;
        let tiles = [rgb_tile(&frame), depth_tile(&frame), flow_tile(&frame), mask_tile(&frame), lighting_tile(&frame)];
        for (col, tile) in tiles.iter().enumerate() {
            image::imageops::replace(
                &mut sheet,
                tile,
                (col as u32 * (w + gap)) as i64,
                (row as u32 * (h + gap)) as i64,
            );
        }
        eprintln!(
            "{condition}: exposure {:.3} (time {:.1} ms, gain {:.2}), speed {:.1} m/s",
            frame.exposure.value,
            frame.exposure.time * 1e3,
            frame.exposure.gain,
            frame.speed
        );
    }
    sheet.save(&out)?;
    eprintln!("wrote {out}");
    Ok(())
}
