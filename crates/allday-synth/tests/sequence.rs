//! Sequences are reproducible, seeds matter, conditions share the street, the noise follows
//! its Poisson-Gaussian law, bad configuration is refused, and the writer's files read back.

use allday_synth::color::inverse_response;
use allday_synth::config::{BlurConfig, SpeedConfig};
use allday_synth::sensor::NoiseModel;
use allday_synth::write::{FRAME_FOLDERS, write_sequence};
use allday_synth::{Condition, Frame, Sequence, SynthConfig, SynthError};

fn render(config: &SynthConfig) -> Vec<Frame> {
    Sequence::new(config).unwrap().frames().collect()
}

fn bits(f: &Frame) -> Vec<u32> {
    let mut out = Vec::new();
    for p in [&f.rgb, &f.clean, &f.lighting_image, &f.lighting_linear] {
        out.extend(p.data.iter().flatten().map(|v| v.to_bits()));
    }
    out.extend(f.depth.data.iter().map(|v| v.to_bits()));
    out.extend(f.flow.data.iter().flatten().map(|v| v.to_bits()));
    out.extend(f.status.data.iter().map(|&v| v as u32));
    out
}

#[test]
fn same_seed_same_bytes_and_different_seeds_different_streets() {
    let config = SynthConfig {
        condition: Condition::Night,
        width: 64,
        height: 32,
        frames: 3,
        seed: 11,
        motion_blur: BlurConfig { enabled: true, subframes: 3 },
        ..Default::default()
    };
    let a = render(&config);
    let b = render(&config);
    for (x, y) in a.iter().zip(&b) {
        assert!(bits(x) == bits(y), "frame {} differs between two runs", x.index);
        assert_eq!(x.world_from_camera, y.world_from_camera);
    }
    let other = render(&SynthConfig { seed: 12, ..config.clone() });
    let differing = a[0].depth.data.iter().zip(&other[0].depth.data).filter(|(p, q)| (*p - *q).abs() > 0.05).count();
    assert!(differing > a[0].depth.data.len() / 4, "seeds 11 and 12 look alike ({differing} depths differ)");
}

#[test]
fn every_condition_renders_the_same_street_and_drive() {
    let base = SynthConfig { width: 64, height: 32, frames: 2, seed: 5, ..Default::default() };
    let day = render(&SynthConfig { condition: Condition::Day, ..base.clone() });
    let night = render(&SynthConfig { condition: Condition::Night, ..base.clone() });
    for (d, n) in day.iter().zip(&night) {
        assert_eq!(d.depth.data, n.depth.data);
        assert_eq!(d.world_from_camera, n.world_from_camera);
        assert_eq!(
            d.flow.data.iter().flatten().map(|v| v.to_bits()).collect::<Vec<_>>(),
            n.flow.data.iter().flatten().map(|v| v.to_bits()).collect::<Vec<_>>()
        );
        let mean = |f: &Frame| f.clean.data.iter().flatten().sum::<f32>() / (3 * f.clean.data.len()) as f32;
        assert!(mean(d) > mean(n) + 0.05, "night should be darker: {} vs {}", mean(d), mean(n));
    }
}

#[test]
fn noise_variance_follows_the_poisson_gaussian_law() {
    let config = SynthConfig { condition: Condition::Night, width: 160, height: 96, frames: 2, ..Default::default() };
    let frames = render(&config);
    let model = NoiseModel::new(&config.noise, frames[0].exposure.gain);
    assert!(frames[0].exposure.gain > 1.0, "night frames should need analogue gain");
    // Bin the clean linear signal; in each bin the noisy signal's variance must be a s + b^2.
    let edges = [0.05f64, 0.08, 0.12, 0.18, 0.27, 0.4, 0.6];
    let mut bins = vec![(0.0f64, 0.0f64, 0.0f64, 0usize); edges.len() - 1];
    for f in &frames {
        for (clean, noisy) in f.signal.data.iter().zip(&f.rgb.data) {
            for c in 0..3 {
                let s = clean[c] as f64;
                if let Some(b) = edges.windows(2).position(|w| s >= w[0] && s < w[1]) {
                    let d = inverse_response(noisy[c]) as f64 - s;
                    let bin = &mut bins[b];
                    bin.0 += s;
                    bin.1 += d;
                    bin.2 += d * d;
                    bin.3 += 1;
                }
            }
        }
    }
    let mut checked = 0;
    for (s, d, d2, n) in bins {
        if n < 2000 {
            continue;
        }
        let nf = n as f64;
        let (mean_s, mean_d) = (s / nf, d / nf);
        let var = d2 / nf - mean_d * mean_d;
        let expected = model.variance(mean_s);
        eprintln!("signal {mean_s:.3}: variance {var:.3e}, law {expected:.3e} ({n} samples)");
        // Sampling error of a variance over n >= 2000 draws is under 3.2 %; the bin's spread of s adds a little.
        assert!((var / expected - 1.0).abs() < 0.08, "at s = {mean_s}: {var} vs {expected}");
        assert!(mean_d.abs() < 4.0 * (expected / nf).sqrt(), "noise is biased at s = {mean_s}");
        checked += 1;
    }
    assert!(checked >= 3, "only {checked} signal bins had enough pixels");
}

#[test]
fn bad_configuration_is_refused_with_the_key_named() {
    let check = |config: SynthConfig, key: &str| match Sequence::new(&config) {
        Err(e @ SynthError::Config { .. }) => assert!(e.to_string().contains(key), "{e} should name {key}"),
        Err(e) => panic!("unexpected error {e}"),
        Ok(_) => panic!("{key}: accepted"),
    };
    check(SynthConfig { width: 0, ..Default::default() }, "width");
    check(SynthConfig { frames: 0, ..Default::default() }, "frames");
    check(SynthConfig { speed: SpeedConfig { max: 120.0, ..Default::default() }, ..Default::default() }, "speed.max");
    check(
        SynthConfig { speed: SpeedConfig { min: f64::NAN, ..Default::default() }, ..Default::default() },
        "speed.min",
    );
    check(SynthConfig { frame_rate: 0.0, ..Default::default() }, "frame_rate");
    let unknown = SynthConfig::from_toml("condition = \"twilight\"", std::path::Path::new("synth.toml")).unwrap_err();
    assert!(unknown.to_string().contains("twilight") && unknown.to_string().contains("synth.toml"), "{unknown}");
}

#[test]
fn written_sequences_read_back() {
    let scratch = tempfile::Builder::new().prefix("allday-synth-write-").tempdir().unwrap();
    let dir = scratch.path().to_path_buf();
    let config = SynthConfig { width: 48, height: 32, frames: 12, condition: Condition::Dusk, ..Default::default() };
    let seq = Sequence::new(&config).unwrap();
    let mut calls = 0;
    let written = write_sequence(&seq, &dir, |done, total| {
        calls += 1;
        assert!(done <= total);
    })
    .unwrap();
    assert_eq!((calls, written.frames), (12, 12));
    let first = seq.frames().next().unwrap();
    let ts = first.timestamp_us;
    for folder in FRAME_FOLDERS {
        let ext = if ["rgb", "clean", "mask", "status"].contains(&folder) { "png" } else { "npy" };
        assert!(dir.join(folder).join(format!("{ts}.{ext}")).is_file(), "{folder}/{ts}.{ext} missing");
    }
    let (shape, depth) = allday_base::npy::read_npy(&dir.join("depth").join(format!("{ts}.npy"))).unwrap();
    assert_eq!(shape, vec![32, 48]);
    assert_eq!(depth, first.depth.data);
    let (fshape, _) = allday_base::npy::read_npy(&dir.join("flow").join(format!("{ts}.npy"))).unwrap();
    assert_eq!(fshape, vec![32, 48, 2]);
    let (cshape, c) = allday_base::npy::read_npy(&dir.join("lighting_image").join(format!("{ts}.npy"))).unwrap();
    assert_eq!(cshape, vec![32, 48]);
    assert_eq!(
        c.iter().map(|v| v.to_bits()).collect::<Vec<_>>(),
        first.lighting_image_scalar.data.iter().map(|v| v.to_bits()).collect::<Vec<_>>()
    );
    let rgb = image::open(dir.join("rgb").join(format!("{ts}.png"))).unwrap().to_rgb8();
    assert_eq!(rgb.dimensions(), (48, 32));
    let meta: toml::Table = std::fs::read_to_string(dir.join("sequence.toml")).unwrap().parse().unwrap();
    assert_eq!(meta["condition"].as_str(), Some("dusk"));
    assert_eq!(meta["intrinsics"]["width"].as_integer(), Some(48));
    let poses = std::fs::read_to_string(dir.join("poses.txt")).unwrap();
    let line = poses.lines().find(|l| !l.starts_with('#')).unwrap();
    assert_eq!(line.split_whitespace().count(), 13);
    assert!(line.starts_with(&ts.to_string()));
    let timestamps: Vec<u64> = seq.timestamps_us();
    for name in ["train_stride_1.txt", "train_stride_2.txt", "val.txt", "test.txt"] {
        let text = std::fs::read_to_string(dir.join("splits").join(name)).unwrap();
        for l in text.lines() {
            let t: Vec<u64> = l.split_whitespace().map(|v| v.parse().unwrap()).collect();
            assert!(
                t.len() == 3 && t.iter().all(|x| timestamps.contains(x)) && t[0] < t[1] && t[1] < t[2],
                "{name}: {l}"
            );
        }
    }
}

#[test]
fn a_longer_sequence_starts_with_the_shorter_one() {
    let short =
        SynthConfig { width: 48, height: 32, frames: 3, condition: Condition::Night, seed: 21, ..Default::default() };
    let long = SynthConfig { frames: 40, ..short.clone() };
    let a = render(&short);
    let b: Vec<Frame> = Sequence::new(&long).unwrap().frames().take(3).collect();
    for (x, y) in a.iter().zip(&b) {
        assert!(bits(x) == bits(y), "frame {} depends on the sequence length", x.index);
    }
}
