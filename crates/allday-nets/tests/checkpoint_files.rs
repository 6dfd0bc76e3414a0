//! Checkpoint files as PyTorch writes them: a `.pth` state dict read with no conversion.

use allday_nets::{InitKind, Params};
use candle_core::{DType, Device};
use std::path::Path;

fn fixture(name: &str) -> std::path::PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/pth").join(name)
}

#[test]
fn a_torch_saved_state_dict_loads_by_name() {
    let (params, b) = Params::new(&Device::Cpu, DType::F32);
    let a = b.pp("a");
    a.get(&[2, 3], "weight", InitKind::Const(0.0)).unwrap();
    a.get(&[2], "bias", InitKind::Const(0.0)).unwrap();
    params.load(fixture("tiny.pth")).unwrap();
    let value = |name: &str| {
        let named = params.named();
        named.iter().find(|(n, _)| n == name).unwrap().1.as_tensor().flatten_all().unwrap().to_vec1::<f32>().unwrap()
    };
    assert_eq!(value("a.weight"), [0.5, -1.0, 2.0, 3.25, 0.0, -0.125]);
    assert_eq!(value("a.bias"), [1.5, -2.5]);
}

#[test]
fn a_truncated_pth_is_an_error_naming_it() {
    let scratch = tempfile::Builder::new().prefix("allday-pth-").tempdir().unwrap();
    let dir = scratch.path().to_path_buf();
    std::fs::create_dir_all(&dir).unwrap();
    let bytes = std::fs::read(fixture("tiny.pth")).unwrap();
    let cut = dir.join("cut.pth");
    std::fs::write(&cut, &bytes[..bytes.len() / 2]).unwrap();
    let (params, b) = Params::new(&Device::Cpu, DType::F32);
    b.pp("a").get(&[2], "bias", InitKind::Const(0.0)).unwrap();
    let err = params.load(&cut).unwrap_err().to_string();
    assert!(err.contains("cut.pth"), "{err}");
}
