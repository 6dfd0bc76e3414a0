//! Renders what the foundation crates compute, to look at: the flow colour wheel, a
//! synthetic rigid flow, and a view reconstruction with its in-bounds mask M_t.
//!
//! `cargo run --release --example render_foundations -- OUT_DIR` (default `runs/render`).

use allday::flow::{color_wheel_legend, flow_to_image};
use allday::geometry::{
    Intrinsics, Padding, backproject, pixel_grid, project, reconstruct, transformation_from_parameters,
};
use allday_geometry::IntrinsicsTensors;
use candle_core::{DType, Device, Tensor};
use image::{Rgb, RgbImage};
use std::path::PathBuf;

/// A `[1,3,H,W]` test card: a checkerboard under a colour gradient.
fn test_card(h: usize, w: usize) -> candle_core::Result<Tensor> {
    let mut v = vec![0f32; 3 * h * w];
    for y in 0..h {
        for x in 0..w {
            let check = if ((x / 16) + (y / 16)) % 2 == 0 { 0.85 } else { 0.25 };
            let (u, t) = (x as f32 / w as f32, y as f32 / h as f32);
            v[y * w + x] = check * (0.4 + 0.6 * u);
            v[h * w + y * w + x] = check * (0.4 + 0.6 * t);
            v[2 * h * w + y * w + x] = check * (1.0 - 0.5 * u);
        }
    }
    Tensor::from_vec(v, (1, 3, h, w), &Device::Cpu)
}

fn to_rgb(t: &Tensor) -> Result<RgbImage, Box<dyn std::error::Error>> {
    let (_, c, h, w) = t.dims4()?;
    let v = t.flatten_all()?.to_vec1::<f32>()?;
    Ok(RgbImage::from_fn(w as u32, h as u32, |x, y| {
        let px = |ch: usize| (v[(ch.min(c - 1) * h + y as usize) * w + x as usize].clamp(0.0, 1.0) * 255.0) as u8;
        Rgb([px(0), px(1), px(2)])
    }))
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let out: PathBuf = std::env::args().nth(1).unwrap_or_else(|| "runs/render".into()).into();
    std::fs::create_dir_all(&out)?;
    let dev = Device::Cpu;
    color_wheel_legend(129).save(out.join("flow-wheel.png"))?;

    // A camera looking at a slanted ground plane: depth grows towards the horizon.
    let (h, w) = (96usize, 320usize);
    let cam = Intrinsics::new(180.0, 180.0, 159.5, 20.0, w, h)?;
    let rows: Vec<f32> = (0..h).flat_map(|y| vec![(1.6 * cam.fy / ((y as f64 - cam.cy).max(2.0))) as f32; w]).collect();
    let depth = Tensor::from_vec(rows, (1, 1, h, w), &dev)?.clamp(0.5, 80.0)?;
    let (k, inv_k) = (cam.to_tensor(1, &dev)?, cam.inverse_to_tensor(1, &dev)?);
    // The source camera moved 0.6 m forward and turned 2 degrees left.
    let pose = transformation_from_parameters(
        &Tensor::new(&[[0f32, -0.035, 0.0]], &dev)?,
        &Tensor::new(&[[0f32, 0.0, -0.6]], &dev)?,
        false,
    )?;
    let coords = project(&backproject(&depth, &inv_k)?, &k, &pose)?;
    let flow = (coords - pixel_grid(h, w, DType::F32, &dev)?)?.permute((0, 3, 1, 2))?;
    flow_to_image(&flow, None)?.save(out.join("rigid-flow.png"))?;

    let source = test_card(h, w)?;
    let rec = reconstruct(&source, &depth, &k, &inv_k, &pose, None, Padding::Zeros)?;
    to_rgb(&source)?.save(out.join("source.png"))?;
    to_rgb(&rec.image)?.save(out.join("reconstruction.png"))?;
    to_rgb(&rec.mask)?.save(out.join("mask.png"))?;
    let valid = rec.mask.mean_all()?.to_scalar::<f32>()?;
    println!("wrote {} (M_t keeps {:.1} % of pixels)", out.display(), 100.0 * valid);
    Ok(())
}
