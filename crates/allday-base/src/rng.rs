//! A seeded, reproducible random source for initialisation and noise.
//!
//! candle 0.11's CPU `randn` / `rand` use an unseedable thread RNG, so nothing built on
//! them repeats. [`SeededRng`] draws on the host from ChaCha8 (portable and stable
//! across platforms and crate versions); `allday_ops::RandomTensors` uploads its values
//! as tensors.

use crate::error::{BaseError, Result};
use crate::float::Float;
use rand::{Rng, RngCore, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;

/// A seeded random source. Two sources built from the same seed draw the same values.
#[derive(Clone, Debug)]
pub struct SeededRng {
    rng: ChaCha8Rng,
}

/// The complete state of a [`SeededRng`], for checkpoints: restoring it continues the
/// stream exactly where it was saved.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct RngState {
    /// The 32-byte ChaCha seed.
    pub seed: [u8; 32],
    /// The stream number.
    pub stream: u64,
    /// Position in the stream, in 32-bit words.
    pub word_pos: u128,
}

impl SeededRng {
    /// A source seeded from a `u64`.
    pub fn new(seed: u64) -> Self {
        SeededRng { rng: ChaCha8Rng::seed_from_u64(seed) }
    }

    /// An independent source for purpose `stream` (e.g. one per data-loader worker) that
    /// does not depend on how much this one has drawn.
    pub fn fork(&self, stream: u64) -> Self {
        let mut rng = ChaCha8Rng::from_seed(self.rng.get_seed());
        rng.set_stream(stream);
        SeededRng { rng }
    }

    /// A source with a key of its own, derived from this source's key and stream and
    /// `stream`. Unlike [`fork`](Self::fork), which only replaces the stream number (so
    /// `a.fork(1).fork(2)` equals `a.fork(2)`), children nest: `a.child(1).child(2)` and
    /// `a.child(2)` are unrelated, which lets a trainer give each purpose (shuffling,
    /// augmentation, loss noise) a tree of streams that never collide.
    pub fn child(&self, stream: u64) -> Self {
        let mut parent = ChaCha8Rng::from_seed(self.rng.get_seed());
        // Streams are 64-bit: fold the parent's stream into the key derivation.
        parent.set_stream(self.rng.get_stream() ^ stream.rotate_left(32) ^ 0x9e37_79b9_7f4a_7c15);
        parent.set_word_pos(u128::from(stream) << 4);
        let mut key = [0u8; 32];
        parent.fill_bytes(&mut key);
        SeededRng { rng: ChaCha8Rng::from_seed(key) }
    }

    /// A uniformly random permutation of `0..n` (Fisher-Yates).
    pub fn permutation(&mut self, n: usize) -> Vec<usize> {
        let mut v: Vec<usize> = (0..n).collect();
        for i in (1..n).rev() {
            let j = self.rng.random_range(0..=i);
            v.swap(i, j);
        }
        v
    }

    /// The state to save.
    pub fn state(&self) -> RngState {
        RngState { seed: self.rng.get_seed(), stream: self.rng.get_stream(), word_pos: self.rng.get_word_pos() }
    }

    /// A source restored from a saved state.
    pub fn from_state(state: RngState) -> Self {
        let mut rng = ChaCha8Rng::from_seed(state.seed);
        rng.set_stream(state.stream);
        rng.set_word_pos(state.word_pos);
        SeededRng { rng }
    }

    /// One uniform draw in `[0, 1)`.
    pub fn next_f64(&mut self) -> f64 {
        self.rng.random::<f64>()
    }

    /// One uniform integer in `[0, n)`; `n` must be positive.
    pub fn below(&mut self, n: u64) -> Result<u64> {
        if n == 0 {
            return Err(BaseError::invalid("n", "must be positive"));
        }
        Ok(self.rng.random_range(0..n))
    }

    /// One standard normal draw (Box-Muller on two uniforms).
    pub fn next_normal(&mut self) -> f64 {
        let u1 = 1.0 - self.next_f64(); // (0, 1]
        let u2 = self.next_f64();
        (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
    }

    /// One Poisson draw of mean `lambda` (0 for `lambda <= 0`): Knuth's product method for
    /// means up to 40, above that a normal with the same mean and variance (they agree to
    /// well under a percent there), floored at 0.
    pub fn next_poisson(&mut self, lambda: f64) -> f64 {
        if lambda.is_nan() || lambda <= 0.0 {
            return 0.0;
        }
        if lambda > 40.0 {
            return (lambda + lambda.sqrt() * self.next_normal()).max(0.0);
        }
        let limit = (-lambda).exp();
        let (mut k, mut p) = (0.0, self.next_f64());
        while p > limit {
            k += 1.0;
            p *= self.next_f64();
        }
        k
    }

    /// `n` values uniform in `[lo, hi)`, drawn in order.
    pub fn uniform_values(&mut self, n: usize, lo: f64, hi: f64) -> Result<Vec<f64>> {
        if !(lo.is_finite() && hi.is_finite() && lo <= hi) {
            return Err(BaseError::invalid("lo/hi", format!("need finite lo <= hi, got [{lo}, {hi})")));
        }
        Ok((0..n).map(|_| lo + (hi - lo) * self.next_f64()).collect())
    }

    /// `n` values normal with `mean` and standard deviation `std`, computed in f64 and
    /// rounded to `T`.
    pub fn normal_values<T: Float + Default>(&mut self, n: usize, mean: f64, std: f64) -> Result<Vec<T>> {
        if !(mean.is_finite() && std.is_finite() && std >= 0.0) {
            return Err(BaseError::invalid("std", format!("need finite mean and std >= 0, got {mean}, {std}")));
        }
        // Both values of each Box-Muller pair (sin and cos): half the uniforms, logs and
        // square roots of one draw per value. The uniforms are drawn in order; the
        // transform, which is most of the cost of the per-pixel tie-breaking noise of every
        // training step, runs in parallel.
        let uniforms: Vec<[f64; 2]> = (0..n.div_ceil(2)).map(|_| [1.0 - self.next_f64(), self.next_f64()]).collect();
        let mut v = vec![T::default(); 2 * uniforms.len()];
        v.par_chunks_mut(2).zip(uniforms.par_iter()).with_min_len(4096).for_each(|(o, &[u1, u2])| {
            let r = (-2.0 * u1.ln()).sqrt();
            let (s, c) = (std::f64::consts::TAU * u2).sin_cos();
            o[0] = T::of_f64(mean + std * r * c);
            o[1] = T::of_f64(mean + std * r * s);
        });
        v.truncate(n);
        Ok(v)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_seed_repeats_and_a_restored_state_continues_the_stream() {
        let (mut a, mut b) = (SeededRng::new(5), SeededRng::new(5));
        assert_eq!(a.normal_values::<f64>(7, 0.0, 1.0).unwrap(), b.normal_values::<f64>(7, 0.0, 1.0).unwrap());
        let saved = a.state();
        let next = a.uniform_values(3, -1.0, 1.0).unwrap();
        assert_eq!(SeededRng::from_state(saved).uniform_values(3, -1.0, 1.0).unwrap(), next);
        assert_ne!(SeededRng::new(6).next_f64(), SeededRng::new(5).next_f64());
    }

    #[test]
    fn children_nest_while_forks_only_replace_the_stream() {
        let root = SeededRng::new(1);
        assert_eq!(root.fork(1).fork(2).next_f64_copy(), root.fork(2).next_f64_copy());
        assert_ne!(root.child(1).child(2).next_f64_copy(), root.child(2).next_f64_copy());
    }

    #[test]
    fn normal_values_have_the_asked_moments_and_f32_rounds_the_f64_draws() {
        let v = SeededRng::new(2).normal_values::<f64>(20_001, 3.0, 0.5).unwrap();
        let mean = v.iter().sum::<f64>() / v.len() as f64;
        let var = v.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / v.len() as f64;
        assert!((mean - 3.0).abs() < 0.02 && (var.sqrt() - 0.5).abs() < 0.02, "mean {mean}, std {}", var.sqrt());
        let single = SeededRng::new(2).normal_values::<f32>(20_001, 3.0, 0.5).unwrap();
        assert!(v.iter().zip(&single).all(|(&d, &s)| d as f32 == s));
        assert!(SeededRng::new(2).normal_values::<f32>(3, 0.0, -1.0).is_err());
        assert!(SeededRng::new(2).uniform_values(3, 1.0, 0.0).is_err());
        assert!(SeededRng::new(2).below(0).is_err());
    }

    impl SeededRng {
        fn next_f64_copy(&self) -> f64 {
            self.clone().next_f64()
        }
    }
}
