//! Batches: samples loaded in parallel (rayon), augmented from per-sample random streams
//! (so a batch does not depend on the thread count or the loading order), and stacked into
//! the tensors the loss takes.

use super::{Augmentation, DataError, Dataset, Frame};
use allday_denoise::ImageTensors;
use allday_geometry::{Intrinsics, IntrinsicsTensors};
use allday_ops::SeededRng;
use candle_core::{Device, Tensor};
use rayon::prelude::*;

/// One batch as tensors.
#[derive(Debug)]
pub struct TensorBatch {
    /// Network inputs per offset (target first), `[B,3,H,W]`, colour-jittered where drawn.
    pub inputs: Vec<Tensor>,
    /// Loss images per offset, the same frames without jitter.
    pub loss_images: Vec<Tensor>,
    /// Intrinsics `[B,3,3]` (flipped where the sample was).
    pub k: Tensor,
    /// Their inverses.
    pub inv_k: Tensor,
}

/// One loaded, augmented sample.
struct Loaded {
    inputs: Vec<Frame>,
    frames: Vec<Frame>,
    camera: Intrinsics,
}

/// Loads `indices` of `dataset`, augmenting sample i from `stream.fork(i)`.
pub fn load_batch(
    dataset: &dyn Dataset,
    indices: &[usize],
    stream: &SeededRng,
    color_jitter: bool,
    flip: bool,
    device: &Device,
) -> Result<TensorBatch, DataError> {
    if indices.is_empty() {
        return Err(DataError::Invalid { arg: "indices", reason: "an empty batch".into() });
    }
    let loaded: Vec<Loaded> = indices
        .par_iter()
        .map(|&i| {
            let mut sample = dataset.sample(i)?;
            let augmentation = Augmentation::draw(&mut stream.fork(i as u64), color_jitter, flip);
            augmentation.flip_sample(&mut sample);
            let inputs = sample.frames.iter().map(|f| augmentation.network_input(f)).collect();
            let frames = match sample.loss_frames {
                Some(loss) if loss.len() == sample.frames.len() => loss,
                Some(_) => {
                    return Err(DataError::Invalid {
                        arg: "dataset",
                        reason: format!("sample {i}: one loss image per frame"),
                    });
                }
                None => sample.frames,
            };
            Ok(Loaded { inputs, frames, camera: sample.intrinsics })
        })
        .collect::<Result<_, DataError>>()?;
    let offsets = loaded[0].frames.len();
    let size = (loaded[0].frames[0].width, loaded[0].frames[0].height);
    if loaded.iter().any(|s| s.frames.len() != offsets || s.frames.iter().any(|x| (x.width, x.height) != size)) {
        return Err(DataError::Invalid {
            arg: "dataset",
            reason: "samples of one batch differ in frames or size".into(),
        });
    }
    let tensor = |e: allday_denoise::DenoiseError| DataError::Invalid { arg: "batch", reason: e.to_string() };
    let per_offset = |pick: fn(&Loaded) -> &Vec<Frame>| -> Result<Vec<Tensor>, DataError> {
        (0..offsets)
            .map(|o| Frame::stack(&loaded.iter().map(|s| &pick(s)[o]).collect::<Vec<_>>(), device).map_err(tensor))
            .collect()
    };
    let cameras: Vec<Intrinsics> = loaded.iter().map(|s| s.camera).collect();
    let geometry = |e: allday_geometry::GeometryError| DataError::Invalid { arg: "intrinsics", reason: e.to_string() };
    Ok(TensorBatch {
        inputs: per_offset(|s| &s.inputs)?,
        loss_images: per_offset(|s| &s.frames)?,
        k: Intrinsics::stack(&cameras, device).map_err(geometry)?,
        inv_k: Intrinsics::stack_inverse(&cameras, device).map_err(geometry)?,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::data::{Dataset, Sample};

    struct Toy;
    impl Dataset for Toy {
        fn len(&self) -> usize {
            6
        }
        fn sample(&self, index: usize) -> Result<Sample, DataError> {
            let frame = |o: usize| Frame {
                width: 4,
                height: 2,
                pixels: (0..8).map(|p| [(index * 10 + o + p) as f32 / 100.0, 0.5, 0.25]).collect(),
            };
            Ok(Sample {
                frames: vec![frame(0), frame(1), frame(2)],
                offsets: vec![0, -1, 1],
                intrinsics: Intrinsics::new(5.0, 5.0, 1.2, 0.5, 4, 2).unwrap(),
                timestamp_us: index as u64,
                loss_frames: None,
                paths: Vec::new(),
            })
        }
    }

    #[test]
    fn batches_are_deterministic_and_per_sample() {
        let dev = Device::Cpu;
        let stream = SeededRng::new(3).fork(1);
        let a = load_batch(&Toy, &[0, 1, 2, 3, 4, 5], &stream, true, true, &dev).unwrap();
        let b = load_batch(&Toy, &[0, 1, 2, 3, 4, 5], &stream, true, true, &dev).unwrap();
        let v = |t: &Tensor| t.flatten_all().unwrap().to_vec1::<f32>().unwrap();
        assert_eq!(a.inputs.len(), 3);
        assert_eq!(a.inputs[0].dims(), &[6, 3, 2, 4]);
        assert_eq!(v(&a.inputs[1]), v(&b.inputs[1]));
        // A sample's augmentation does not depend on its batch-mates.
        let single = load_batch(&Toy, &[4], &stream, true, true, &dev).unwrap();
        assert_eq!(v(&single.loss_images[0]), v(&a.loss_images[0].get(4).unwrap().unsqueeze(0).unwrap()));
        // Flipped samples carry cx' = W - 1 - cx; loss images are never jittered.
        let k = a.k.to_vec3::<f32>().unwrap();
        assert!(k.iter().all(|m| (m[0][2] - 1.2).abs() < 1e-6 || (m[0][2] - 1.8).abs() < 1e-6));
        assert!(load_batch(&Toy, &[], &stream, true, true, &dev).is_err());
    }
}
