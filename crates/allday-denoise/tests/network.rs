//! The UNet has Neighbor2Neighbor's parameter names and shapes, its transposed convs agree
//! with candle's, checkpoints round-trip, training lowers the loss, and the frozen denoiser
//! handles any size without tracking gradients.

use allday_denoise::unet::UpConv;
use allday_denoise::{Denoiser, DenoiserTrainer, Image, ImageTensors, Noise, TrainConfig, Unet};
use allday_ops::RandomTensors;
use allday_ops::SeededRng;
use candle_core::{DType, Device, Tensor, Var};

#[test]
fn parameter_names_and_shapes_are_neighbor2neighbors() {
    let net = Unet::initialised(0, &Device::Cpu).unwrap();
    let named: std::collections::BTreeMap<String, Vec<usize>> =
        net.params().named().into_iter().map(|(k, v)| (k, v.dims().to_vec())).collect();
    // From arch_unet.py: UNet(in_nc=3, out_nc=3, n_feature=48, blindspot=False).
    let mut expected = vec![("enc_conv0".to_string(), vec![48, 3, 3, 3])];
    for i in 1..=6 {
        expected.push((format!("enc_conv{i}"), vec![48, 48, 3, 3]));
    }
    expected.push(("up5.deconv".into(), vec![48, 48, 2, 2]));
    for l in [4, 3, 2, 1] {
        expected.push((format!("up{l}.deconv"), vec![96, 96, 2, 2]));
    }
    expected.push(("dec_conv5a".into(), vec![96, 96, 3, 3]));
    expected.push(("dec_conv5b".into(), vec![96, 96, 3, 3]));
    for l in [4, 3, 2] {
        expected.push((format!("dec_conv{l}a"), vec![96, 144, 3, 3]));
        expected.push((format!("dec_conv{l}b"), vec![96, 96, 3, 3]));
    }
    expected.push(("dec_conv1a".into(), vec![96, 99, 3, 3]));
    expected.push(("dec_conv1b".into(), vec![96, 96, 3, 3]));
    expected.push(("nin_a".into(), vec![96, 96, 1, 1]));
    expected.push(("nin_b".into(), vec![96, 96, 1, 1]));
    expected.push(("nin_c".into(), vec![3, 96, 1, 1]));
    let mut want = std::collections::BTreeMap::new();
    for (name, shape) in expected {
        // ConvTranspose2d weights are [in, out, k, k]; every layer has a bias of its output width.
        let out = if name.starts_with("up") { shape[1] } else { shape[0] };
        want.insert(format!("{name}.bias"), vec![out]);
        want.insert(format!("{name}.weight"), shape);
    }
    assert_eq!(named, want);
    // 1.3 M parameters, as the paper's network.
    assert_eq!(net.params().num_parameters(), want.values().map(|s| s.iter().product::<usize>()).sum::<usize>());
}

#[test]
fn transposed_conv_matches_candles_values_and_gradients() {
    let dev = Device::Cpu;
    let net = Unet::initialised(3, &dev).unwrap();
    let w = net.params().named().into_iter().find(|(k, _)| k == "up4.deconv.weight").unwrap().1;
    let b = net.params().named().into_iter().find(|(k, _)| k == "up4.deconv.bias").unwrap().1;
    // Non-zero bias to check its broadcast.
    b.set(&Tensor::arange(0f32, 96., &dev).unwrap().affine(0.01, -0.3).unwrap()).unwrap();
    let up = UpConv::from_tensors(w.as_tensor().clone(), b.as_tensor().clone()).unwrap();
    let x = Var::from_tensor(&SeededRng::new(9).normal((3, 96, 5, 7), 0.0, 1.0, DType::F32, &dev).unwrap()).unwrap();
    let fast = up.forward(x.as_tensor()).unwrap();
    let reference = up.forward_composed(x.as_tensor()).unwrap();
    assert_eq!(fast.dims(), &[3, 96, 10, 14]);
    let diff = (&fast - &reference).unwrap().abs().unwrap().max_all().unwrap().to_scalar::<f32>().unwrap();
    assert!(diff < 1e-5, "forward differs by {diff}");
    // Gradients with respect to the input and the weight, through a weighted sum.
    let weights = SeededRng::new(2).normal(fast.dims(), 0.0, 1.0, DType::F32, &dev).unwrap();
    let g_fast = (&fast * &weights).unwrap().sum_all().unwrap().backward().unwrap();
    let g_ref = (&reference * &weights).unwrap().sum_all().unwrap().backward().unwrap();
    for (name, t) in [("x", x.as_tensor()), ("weight", w.as_tensor()), ("bias", b.as_tensor())] {
        let (a, r) = (g_fast.get(t).unwrap(), g_ref.get(t).unwrap());
        let d = (a - r).unwrap().abs().unwrap().max_all().unwrap().to_scalar::<f32>().unwrap();
        let scale = r.abs().unwrap().max_all().unwrap().to_scalar::<f32>().unwrap();
        assert!(d < 1e-4 * scale.max(1.0), "gradient of {name} differs by {d} (scale {scale})");
    }
}

fn noisy_images(n: usize) -> Vec<Image> {
    // Night frames of the synthetic benchmark: noisy camera images.
    let config = allday_synth::SynthConfig {
        condition: allday_synth::Condition::Night,
        width: 128,
        height: 64,
        frames: n,
        ..Default::default()
    };
    let seq = allday_synth::Sequence::new(&config).unwrap();
    seq.frames().map(|f| Image::new(f.rgb.width, f.rgb.height, f.rgb.data).unwrap()).collect()
}

#[test]
fn a_short_training_run_lowers_the_loss_and_checkpoints_round_trip() {
    let dev = Device::Cpu;
    let images = noisy_images(3);
    let net = Unet::initialised_scaled(1, 1.0, &dev).unwrap();
    // The loss on a fixed batch with a fixed neighbour choice, before and after training.
    let fixed: Vec<Tensor> = images
        .iter()
        .map(|i| {
            let crop = Image::new(64, 64, i.crop(32, 0, 64, false, false).unwrap()).unwrap();
            crop.to_tensor(&dev).unwrap()
        })
        .collect();
    let fixed = Tensor::cat(&fixed, 0).unwrap();
    let eval = |net: &Unet| allday_denoise::n2n_loss(net, &fixed, 1.0, &mut SeededRng::new(77)).unwrap().reconstruction;
    let before = eval(&net);
    let config = TrainConfig { steps: 24, batch: 2, crop: 64, seed: 5, ..Default::default() };
    let logs = DenoiserTrainer::new(&net, config.clone(), Noise::AsIs).unwrap().run(&images, |_| {}).unwrap();
    assert!(logs.iter().all(|l| l.loss.is_finite() && l.reconstruction.is_finite()));
    let after = eval(&net);
    eprintln!("fixed-batch reconstruction loss {before:.5} -> {after:.5}");
    assert!(after < 0.5 * before, "reconstruction loss {before:.5} -> {after:.5}");
    // The schedule: lr halves at 20/40/60/80 %, gamma ramps to 2.
    assert_eq!(logs[0].learning_rate, 3e-4);
    assert!((logs[23].learning_rate - 3e-4 / 16.0).abs() < 1e-12);
    assert!((logs[23].gamma - 2.0).abs() < 1e-12 && logs[0].gamma < 0.1);

    let scratch = tempfile::Builder::new().prefix("allday-denoise-").tempdir().unwrap();
    let dir = scratch.path().to_path_buf();
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("n2n.safetensors");
    net.save(&path).unwrap();
    let back = Unet::load(&path, &dev).unwrap();
    let x = images[0].to_tensor(&dev).unwrap();
    let (a, b) = (Denoiser::new(&net).denoise(&x).unwrap(), Denoiser::new(&back).denoise(&x).unwrap());
    assert_eq!(a.flatten_all().unwrap().to_vec1::<f32>().unwrap(), b.flatten_all().unwrap().to_vec1::<f32>().unwrap());
    // A DataParallel checkpoint (`module.` prefix) loads too; a foreign one names what is missing.
    let tensors: std::collections::HashMap<String, Tensor> =
        net.params().named().into_iter().map(|(k, v)| (format!("module.{k}"), v.as_tensor().clone())).collect();
    let prefixed = dir.join("module.safetensors");
    candle_core::safetensors::save(&tensors, &prefixed).unwrap();
    assert!(Unet::load(&prefixed, &dev).is_ok());
    let mut partial = tensors.clone();
    partial.remove("module.nin_c.weight");
    candle_core::safetensors::save(&partial, &prefixed).unwrap();
    let err = Unet::load(&prefixed, &dev).unwrap_err().to_string();
    assert!(err.contains("nin_c.weight"), "{err}");
}

#[test]
fn the_frozen_denoiser_takes_any_size_and_tracks_no_gradient() {
    let dev = Device::Cpu;
    let net = Unet::initialised(2, &dev).unwrap();
    let x = Var::from_tensor(&SeededRng::new(3).uniform((2, 3, 50, 70), 0.0, 1.0, DType::F32, &dev).unwrap()).unwrap();
    let out = Denoiser::new(&net).denoise(x.as_tensor()).unwrap();
    assert_eq!(out.dims(), &[2, 3, 50, 70]);
    assert!(!out.track_op(), "the denoiser's output must not be part of any graph");
    let v: Vec<f32> = out.flatten_all().unwrap().to_vec1().unwrap();
    assert!(v.iter().all(|p| (0.0..=1.0).contains(p)));
    // Tiling changes only what the network sees near tile seams.
    let big = SeededRng::new(4).uniform((1, 3, 96, 200), 0.0, 1.0, DType::F32, &dev).unwrap();
    let whole = Denoiser::new(&net).denoise(&big).unwrap();
    let tiled = Denoiser::new(&net).with_tiling(96, 32).unwrap().denoise(&big).unwrap();
    assert_eq!(tiled.dims(), whole.dims());
    let d = (&whole - &tiled).unwrap().abs().unwrap().mean_all().unwrap().to_scalar::<f32>().unwrap();
    let m = whole.abs().unwrap().mean_all().unwrap().to_scalar::<f32>().unwrap();
    assert!(d < 0.05 * m.max(1e-3), "tiled differs from whole by {d} (mean {m})");
    assert!(Denoiser::new(&net).with_tiling(100, 32).is_err());
    assert!(Denoiser::new(&net).denoise(&Tensor::zeros((1, 4, 8, 8), DType::F32, &dev).unwrap()).is_err());
    assert!(net.forward(&Tensor::zeros((1, 3, 48, 64), DType::F32, &dev).unwrap()).is_err());
}

#[test]
fn denoise_folder_writes_each_image_once() {
    let dev = Device::Cpu;
    let scratch = tempfile::Builder::new().prefix("allday-denoise-folder-").tempdir().unwrap();
    let dir = scratch.path().to_path_buf();
    let (input, output) = (dir.join("in"), dir.join("out"));
    std::fs::create_dir_all(&input).unwrap();
    for (i, size) in [(40usize, 24usize), (40, 24), (33, 17)].iter().enumerate() {
        let img = Image::new(size.0, size.1, (0..size.0 * size.1).map(|k| [(k % 5) as f32 / 5.0, 0.5, 0.2]).collect())
            .unwrap();
        img.save_png(&input.join(format!("{i}.png"))).unwrap();
    }
    std::fs::write(input.join("notes.txt"), "not an image").unwrap();
    let net = Unet::initialised(0, &dev).unwrap();
    let denoiser = Denoiser::new(&net);
    assert_eq!(allday_denoise::denoise_folder(&denoiser, &input, &output, 2, &dev).unwrap(), 3);
    let back = Image::open(&output.join("2.png")).unwrap();
    assert_eq!((back.width, back.height), (33, 17));
    // Already denoised frames are kept: a second run writes nothing.
    assert_eq!(allday_denoise::denoise_folder(&denoiser, &input, &output, 2, &dev).unwrap(), 0);
    assert!(allday_denoise::denoise_folder(&denoiser, &dir.join("missing"), &output, 2, &dev).is_err());
}
