//! Batched, differentiable camera geometry on tensors (Monodepth2's `BackprojectDepth`,
//! `Project3D` and `transformation_from_parameters`).

use crate::error::Result;
use allday_ops::{OpsError, check};
use candle_core::{D, DType, Device, Tensor};

/// Guard added to z before the perspective division, as Monodepth2.
pub const PROJECTION_EPS: f64 = 1e-7;

fn shape_err(arg: &'static str, expected: &str, got: &[usize]) -> OpsError {
    OpsError::Shape { arg, expected: expected.to_string(), got: got.to_vec() }
}

/// `[1,H,W,2]` grid of pixel coordinates (x = column first, y = row), pixel centres at
/// integers.
pub fn pixel_grid(height: usize, width: usize, dtype: DType, device: &Device) -> Result<Tensor> {
    let xs = Tensor::arange(0u32, width as u32, device)?.to_dtype(dtype)?;
    let ys = Tensor::arange(0u32, height as u32, device)?.to_dtype(dtype)?;
    let xs = xs.reshape((1, width, 1))?.broadcast_as((height, width, 1))?;
    let ys = ys.reshape((height, 1, 1))?.broadcast_as((height, width, 1))?;
    Ok(Tensor::cat(&[xs, ys], 2)?.unsqueeze(0)?)
}

/// Back-projects `depth` `[B,1,H,W]` (metric z) through `inv_k` `[B,3,3]` to camera
/// points `[B,3,H,W]`: `p = depth * K^-1 [x, y, 1]^T`. A NaN or infinite depth is an
/// error naming `depth` (the check reads the depth once; it costs well under a
/// millisecond at training resolutions).
pub fn backproject(depth: &Tensor, inv_k: &Tensor) -> Result<Tensor> {
    let d = check::tensor(depth, "depth", 4, "[B,1,H,W]")?;
    check::finite(depth, "depth")?;
    check::dim_eq(d, 1, 1, "depth", "[B,1,H,W]")?;
    let k = check::tensor(inv_k, "inv_k", 3, "[B,3,3]")?;
    if k[0] != d[0] || k[1] != 3 || k[2] != 3 {
        return Err(shape_err("inv_k", &format!("[{},3,3] (batch of `depth`)", d[0]), k).into());
    }
    check::same_dtype(depth, inv_k, "inv_k")?;
    let (b, _, h, w) = depth.dims4()?;
    let grid = pixel_grid(h, w, depth.dtype(), depth.device())?.reshape((h * w, 2))?.t()?;
    let ones = Tensor::ones((1, h * w), depth.dtype(), depth.device())?;
    let pix = Tensor::cat(&[grid, ones], 0)?; // [3, HW]
    let rays = inv_k.broadcast_matmul(&pix)?; // [B, 3, HW]
    let pts = rays.broadcast_mul(&depth.reshape((b, 1, h * w))?)?;
    Ok(pts.reshape((b, 3, h, w))?)
}

/// Projects camera points `points` `[B,3,H,W]` transformed by `t` `[B,4,4]` through `k`
/// `[B,3,3]` to pixel coordinates `[B,H,W,2]` (x first): `K (R p + t)`, divided by
/// `z + 1e-7`.
pub fn project(points: &Tensor, k: &Tensor, t: &Tensor) -> Result<Tensor> {
    let p = check::tensor(points, "points", 4, "[B,3,H,W]")?;
    check::dim_eq(p, 1, 3, "points", "[B,3,H,W]")?;
    let kd = check::tensor(k, "k", 3, "[B,3,3]")?;
    if kd[0] != p[0] || kd[1] != 3 || kd[2] != 3 {
        return Err(shape_err("k", &format!("[{},3,3] (batch of `points`)", p[0]), kd).into());
    }
    let td = check::tensor(t, "t", 3, "[B,4,4]")?;
    if td[0] != p[0] || td[1] != 4 || td[2] != 4 {
        return Err(shape_err("t", &format!("[{},4,4] (batch of `points`)", p[0]), td).into());
    }
    check::same_dtype(points, k, "k")?;
    check::same_dtype(points, t, "t")?;
    let (b, _, h, w) = points.dims4()?;
    let proj = k.matmul(&t.narrow(1, 0, 3)?)?; // [B,3,4]
    let flat = points.reshape((b, 3, h * w))?;
    let cam = proj.narrow(2, 0, 3)?.matmul(&flat)?.broadcast_add(&proj.narrow(2, 3, 1)?)?;
    let z = (cam.narrow(1, 2, 1)? + PROJECTION_EPS)?;
    let pix = cam.narrow(1, 0, 2)?.broadcast_div(&z)?; // [B,2,HW]
    Ok(pix.reshape((b, 2, h, w))?.permute((0, 2, 3, 1))?.contiguous()?)
}

/// The pixel coordinates `[B,H,W,2]` (x first) in the source view of every target pixel:
/// `project(backproject(depth, inv_k), k, t)`, the rigid warp of the view-synthesis loss.
/// Differentiable w.r.t. all four inputs. One fused pass on the CPU (unless the
/// [`allday_ops::KernelPolicy`] asks for the composed references), [`warp_coords_composed`] elsewhere.
///
/// ```
/// use allday_geometry::{Intrinsics, IntrinsicsTensors, warp_coords};
/// use candle_core::{DType, Device, Tensor};
/// let dev = Device::Cpu;
/// let cam = Intrinsics::new(50.0, 50.0, 16.0, 8.0, 32, 16)?;
/// let depth = Tensor::full(4f32, (1, 1, 16, 32), &dev)?;
/// let eye = Tensor::eye(4, DType::F32, &dev)?.unsqueeze(0)?;
/// let uv = warp_coords(&depth, &cam.inverse_to_tensor(1, &dev)?, &cam.to_tensor(1, &dev)?, &eye)?;
/// // The identity pose maps every pixel to itself.
/// assert!((uv.get(0)?.get(3)?.get(5)?.to_vec1::<f32>()?[0] - 5.0).abs() < 1e-4);
/// # Ok::<(), Box<dyn std::error::Error>>(())
/// ```
pub fn warp_coords(depth: &Tensor, inv_k: &Tensor, k: &Tensor, t: &Tensor) -> Result<Tensor> {
    let d = check::tensor(depth, "depth", 4, "[B,1,H,W]")?;
    check::finite(depth, "depth")?;
    check::dim_eq(d, 1, 1, "depth", "[B,1,H,W]")?;
    for (arg, m, n) in [("inv_k", inv_k, 3), ("k", k, 3), ("t", t, 4)] {
        let md = check::tensor(m, arg, 3, "[B,n,n]")?;
        if md != [d[0], n, n] {
            return Err(shape_err(arg, &format!("[{},{n},{n}] (batch of `depth`)", d[0]), md).into());
        }
        check::same_dtype(depth, m, arg)?;
    }
    if !allday_ops::use_fused_kernels(depth.device()) {
        return warp_coords_composed(depth, inv_k, k, t);
    }
    let proj = k.matmul(&t.narrow(1, 0, 3)?)?; // [B,3,4]
    Ok(allday_ops::warp::warp_coords(depth, inv_k, &proj, PROJECTION_EPS)?)
}

/// Reference of [`warp_coords`] from candle's ops (any device): [`backproject`] then
/// [`project`].
pub fn warp_coords_composed(depth: &Tensor, inv_k: &Tensor, k: &Tensor, t: &Tensor) -> Result<Tensor> {
    project(&backproject(depth, inv_k)?, k, t)
}

/// Accepts `[B,3]` or `[B,1,3]` (what a pose decoder returns) and gives `[B,3]`.
fn vec3_batch(x: &Tensor, arg: &'static str) -> Result<Tensor> {
    check::float(x, arg)?;
    match x.dims() {
        &[b, 3] if b > 0 => Ok(x.clone()),
        &[b, 1, 3] if b > 0 => Ok(x.squeeze(1)?),
        d => Err(shape_err(arg, "[B,3] or [B,1,3]", d).into()),
    }
}

/// Monodepth2's `transformation_from_parameters`: `axisangle` and `translation` `[B,3]`
/// (or `[B,1,3]`) -> `[B,4,4]` = `Trans(t) R(axisangle)`; with `invert`,
/// `R^T Trans(-t)`, its inverse. Rodrigues' formula with Monodepth2's `1e-7` guard on the
/// angle, differentiable w.r.t. both inputs.
pub fn transformation_from_parameters(axisangle: &Tensor, translation: &Tensor, invert: bool) -> Result<Tensor> {
    let aa = vec3_batch(axisangle, "axisangle")?;
    let tr = vec3_batch(translation, "translation")?;
    if aa.dims() != tr.dims() {
        return Err(shape_err("translation", &format!("{:?} (shape of `axisangle`)", aa.dims()), tr.dims()).into());
    }
    check::same_dtype(&aa, &tr, "translation")?;
    let b = aa.dim(0)?;
    let rot = rotation_from_axisangle(&aa)?; // [B,3,3]
    let (rot, t) = if invert {
        let rt = rot.t()?.contiguous()?;
        let t = rt.matmul(&tr.neg()?.unsqueeze(2)?)?; // -R^T t
        (rt, t)
    } else {
        (rot, tr.unsqueeze(2)?)
    };
    let top = Tensor::cat(&[rot, t], 2)?; // [B,3,4]
    let last = Tensor::new(&[0f64, 0., 0., 1.], aa.device())?
        .to_dtype(aa.dtype())?
        .reshape((1, 1, 4))?
        .broadcast_as((b, 1, 4))?;
    Ok(Tensor::cat(&[top, last.contiguous()?], 1)?)
}

/// Rodrigues' rotation `[B,3,3]` from axis-angle `[B,3]`, as Monodepth2's
/// `rot_from_axisangle` (axis = v / (|v| + 1e-7)).
fn rotation_from_axisangle(aa: &Tensor) -> Result<Tensor> {
    let angle = aa.sqr()?.sum_keepdim(1)?.sqrt()?; // [B,1]
    let axis = aa.broadcast_div(&(&angle + PROJECTION_EPS)?)?;
    let (ca, sa) = (angle.cos()?, angle.sin()?);
    let c = ca.affine(-1.0, 1.0)?;
    let comp = |i: usize| axis.narrow(1, i, 1);
    let (x, y, z) = (comp(0)?, comp(1)?, comp(2)?);
    let (xs, ys, zs) = ((&x * &sa)?, (&y * &sa)?, (&z * &sa)?);
    let (xc, yc, zc) = ((&x * &c)?, (&y * &c)?, (&z * &c)?);
    let (xyc, yzc, zxc) = ((&x * &yc)?, (&y * &zc)?, (&z * &xc)?);
    let entries = [
        ((&x * &xc)? + &ca)?,
        (&xyc - &zs)?,
        (&zxc + &ys)?,
        (&xyc + &zs)?,
        ((&y * &yc)? + &ca)?,
        (&yzc - &xs)?,
        (&zxc - &ys)?,
        (&yzc + &xs)?,
        ((&z * &zc)? + &ca)?,
    ];
    let b = aa.dim(0)?;
    Ok(Tensor::cat(&entries, D::Minus1)?.reshape((b, 3, 3))?)
}
