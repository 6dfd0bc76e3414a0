//! The shipped denoiser behind the shipped guard never makes a loss image worse, and helps
//! at night: checked against the renderer's clean truth on a street it was not trained on
//! (training used streets 101-104).

use allday_denoise::quality::psnr;
use allday_denoise::{Denoiser, Guard, Image, ImageTensors, Unet};
use allday_synth::{Condition, Sequence, SynthConfig};
use candle_core::Device;

/// (noisy, clean) of frame 5 of street 401 under `condition`.
fn frame(condition: Condition, width: usize, height: usize) -> (Image, Image) {
    let config = SynthConfig { seed: 401, condition, width, height, frames: 6, ..Default::default() };
    let f = Sequence::new(&config).unwrap().frames().last().unwrap();
    (Image::new(width, height, f.rgb.data).unwrap(), Image::new(width, height, f.clean.data).unwrap())
}

#[test]
fn guarded_loss_images_are_never_worse_and_better_at_night() {
    let dev = Device::Cpu;
    let net = Unet::shipped(&dev).unwrap();
    let denoiser = Denoiser::new(&net);
    for (width, height) in [(128, 64), (320, 192)] {
        for condition in Condition::ALL {
            let (noisy, clean) = frame(condition, width, height);
            let denoised = Image::from_tensor(&denoiser.denoise(&noisy.to_tensor(&dev).unwrap()).unwrap(), 0).unwrap();
            let (loss, decided) = Guard::SHIPPED.apply(&noisy, &denoised).unwrap();
            let (before, after) = (psnr(&noisy, &clean).unwrap(), psnr(&loss, &clean).unwrap());
            let label = format!("{condition} {width}x{height}: {before:.2} -> {after:.2} dB, {decided:?}");
            assert!(after >= before - 0.2, "the loss image is worse than the raw frame: {label}");
            // docs/denoising.md: +6.2 to +7.0 dB on average over the held-out test streets,
            // +5.1 dB for the worst frame; 4 dB is a floor that any regression breaks.
            if condition == Condition::Night {
                assert!(after >= before + 4.0, "less than +4 dB at night: {label}");
            }
            if condition == Condition::Day {
                assert_eq!(decided.weight, 0.0, "a day frame was denoised: {label}");
            }
        }
    }
}

#[test]
fn the_shipped_model_loads_with_its_names_and_an_id() {
    let net = Unet::shipped(&Device::Cpu).unwrap();
    assert!(net.params().named().iter().any(|(name, _)| name == "nin_c.bias"));
    let id = Unet::shipped_id();
    assert!(id.contains("n2n-synth") && id.contains("fnv1a64"), "{id}");
}
