#![doc = include_str!("../README.md")]

use candle_core::{DType, Device, Tensor, Var};
use std::path::{Path, PathBuf};

/// Errors of the helpers are plain strings: they only ever fail a test.
pub type Result<T> = std::result::Result<T, String>;

fn err(e: impl std::fmt::Display) -> String {
    e.to_string()
}

/// Reads `<dir>/<name>.npy` as an f32 tensor on the CPU.
pub fn fixture(dir: impl AsRef<Path>, name: &str) -> Result<Tensor> {
    let path: PathBuf = dir.as_ref().join(format!("{name}.npy"));
    Tensor::read_npy(&path).and_then(|t| t.to_dtype(DType::F32)).map_err(|e| format!("fixture {}: {e}", path.display()))
}

/// Flattened f64 values of a tensor.
pub fn values(t: &Tensor) -> Result<Vec<f64>> {
    t.flatten_all().and_then(|t| t.to_dtype(DType::F64)).and_then(|t| t.to_vec1::<f64>()).map_err(err)
}

/// Checks `|a - b| <= tol + tol |b|` element-wise (the fixtures' "relative + absolute")
/// and equal shapes. The message names `what` and the worst element.
pub fn assert_close(a: &Tensor, b: &Tensor, tol: f64, what: &str) -> Result<()> {
    if a.dims() != b.dims() {
        return Err(format!("{what}: shape {:?} != {:?}", a.dims(), b.dims()));
    }
    let (va, vb) = (values(a)?, values(b)?);
    let mut worst: Option<(usize, f64)> = None;
    for (i, (x, y)) in va.iter().zip(&vb).enumerate() {
        let excess = (x - y).abs() - (tol + tol * y.abs());
        if (excess > 0.0 || excess.is_nan()) && worst.is_none_or(|(_, e)| excess > e || excess.is_nan()) {
            worst = Some((i, excess));
        }
    }
    match worst {
        None => Ok(()),
        Some((i, _)) => Err(format!("{what}: element {i}: {} vs expected {} (tol {tol})", va[i], vb[i])),
    }
}

/// Compares the analytic gradient of the scalar `f(x)` with central finite differences
/// (step `eps`), element by element, within `tol` (relative + absolute). Runs in f64:
/// `x` is converted. `skip(i)` excludes flat indices where `f` is not differentiable.
pub fn check_gradient(
    x: &Tensor,
    f: impl Fn(&Tensor) -> candle_core::Result<Tensor>,
    eps: f64,
    tol: f64,
    what: &str,
) -> Result<()> {
    let x = x.to_dtype(DType::F64).map_err(err)?;
    let var = Var::from_tensor(&x).map_err(err)?;
    let y = f(var.as_tensor()).map_err(err)?;
    let grads = y.backward().map_err(err)?;
    let analytic = match grads.get(var.as_tensor()) {
        Some(g) => values(g)?,
        None => vec![0.0; x.elem_count()],
    };
    let base = values(&x)?;
    let dims = x.dims().to_vec();
    let eval = |v: &[f64]| -> Result<f64> {
        let t = Tensor::from_vec(v.to_vec(), dims.as_slice(), &Device::Cpu).map_err(err)?;
        f(&t)
            .and_then(|y| y.to_dtype(DType::F64))
            .and_then(|y| y.sum_all())
            .and_then(|y| y.to_scalar::<f64>())
            .map_err(err)
    };
    let mut v = base.clone();
    for i in 0..base.len() {
        v[i] = base[i] + eps;
        let plus = eval(&v)?;
        v[i] = base[i] - eps;
        let minus = eval(&v)?;
        v[i] = base[i];
        let numeric = (plus - minus) / (2.0 * eps);
        if (analytic[i] - numeric).abs() > tol + tol * numeric.abs() {
            return Err(format!("{what}: d/dx[{i}] analytic {} vs numeric {numeric}", analytic[i]));
        }
    }
    Ok(())
}

/// Reads fixture `name` from the `tests/fixtures` of the crate at `manifest_dir` (pass
/// `env!("CARGO_MANIFEST_DIR")`).
pub fn crate_fixture(manifest_dir: &str, name: &str) -> Result<Tensor> {
    fixture(fixture_dir(manifest_dir), name)
}

/// Any error as the `String` the helpers' `Result` carries (for `map_err`).
pub fn msg<E: std::fmt::Display>(e: E) -> String {
    e.to_string()
}

/// The directory `tests/fixtures` of the crate being tested.
pub fn fixture_dir(manifest_dir: &str) -> PathBuf {
    Path::new(manifest_dir).join("tests").join("fixtures")
}

/// Fills `vars` (name, variable) by the shared network fixtures' deterministic rule
/// (fixtures/nets/manifest.json, `fill_rule`), so that a network matches PyTorch's filled
/// the same way without a weight file. `key` maps a variable's name to the Monodepth2
/// state_dict key the rule hashes (the identity for networks named like Monodepth2's).
/// A variable is a batch-norm parameter when its prefix also has a `running_mean`.
pub fn fill_by_fixture_rule(vars: &[(String, Var)], key: impl Fn(&str) -> String) -> Result<()> {
    let names: Vec<&str> = vars.iter().map(|(k, _)| k.as_str()).collect();
    for (name, var) in vars {
        let key = key(name);
        let phase = (key.bytes().map(|b| b as u64).sum::<u64>() % 997) as f64 / 97.0;
        let dims = var.dims().to_vec();
        let n: usize = dims.iter().product();
        let prefix = name.rsplit_once('.').map(|(p, _)| p).unwrap_or("");
        let is_bn = names.contains(&format!("{prefix}.running_mean").as_str());
        let leaf = name.rsplit('.').next().unwrap_or("");
        let value = |s: f64| match (leaf, is_bn) {
            ("running_mean", _) => Ok(0.1 * s),
            ("running_var", _) => Ok(0.75 + 0.25 * s),
            ("weight", true) => Ok(1.0 + 0.1 * s),
            ("bias", _) => Ok(0.1 * s),
            ("weight", false) => Ok(2.0 * s / ((n / dims[0]) as f64).sqrt()),
            _ => Err(format!("fill rule: unexpected tensor {name}")),
        };
        let v =
            (0..n).map(|i| value((0.37 * i as f64 + phase).sin()).map(|v| v as f32)).collect::<Result<Vec<f32>>>()?;
        let t =
            Tensor::from_vec(v, dims.as_slice(), var.device()).and_then(|t| t.to_dtype(var.dtype())).map_err(err)?;
        var.set(&t).map_err(err)?;
    }
    Ok(())
}

/// `max |value - reference| / max |reference|` (the absolute difference when the reference
/// is all zeros), on any device: how far a tensor is from a reference, in units of the
/// reference's largest element — the measure for gradients, whose small elements are sums
/// with cancellation.
pub fn max_relative_difference(value: &Tensor, reference: &Tensor) -> Result<f64> {
    if value.dims() != reference.dims() {
        return Err(format!("shape {:?} != {:?}", value.dims(), reference.dims()));
    }
    let host = |t: &Tensor| t.to_device(&Device::Cpu).and_then(|t| t.to_dtype(DType::F64)).map_err(err);
    let (v, r) = (host(value)?, host(reference)?);
    let max_abs = |t: &Tensor| t.abs().and_then(|t| t.max_all()).and_then(|t| t.to_scalar::<f64>()).map_err(err);
    let (scale, diff) = (max_abs(&r)?, max_abs(&(&v - &r).map_err(err)?)?);
    Ok(if scale > 0.0 { diff / scale } else { diff })
}
