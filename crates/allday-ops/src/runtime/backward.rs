//! Backpropagation with the convolution weights' gradients handed over directly.
//!
//! candle's `Tensor::backward` sums every gradient into a store entry that starts as
//! `zeros_like`: for each weight it writes a zero tensor, then adds the op's gradient to it
//! into a third buffer. For a training step that is four full passes over every weight
//! (ResNet-18: 11 M values, 45 MB) where PyTorch keeps the first gradient as it is. On this
//! project's 2-core machine, handing the weights' gradients over saved 2-7 % of the
//! encoder's forward + backward (docs/benchmarks.md, round 7).
//!
//! [`backward`] runs candle's backward with a collector installed on the calling thread.
//! While it is installed, the fused convolutions give the gradient of a weight (or an
//! input) that is a variable to the collector instead of returning it to candle; the
//! collector keeps the first gradient as it is and adds later ones (a weight used by
//! several convolutions).
//! When candle is done, the collected gradients are merged into its store, added to any
//! gradient candle also computed for the same variable (a weight-decay term, say). The
//! result is the store `loss.backward()` returns, to rounding.
//! A [`crate::KernelPolicy`] with `direct_weight_grads: false` turns the hand-over off,
//! for A/B timing.
//!
//! ```
//! use allday_ops::{ConvSpec, backward, conv2d};
//! use candle_core::{Device, Tensor, Var};
//!
//! let x = Var::new(&[[[[1f32, 2.], [3., 4.]]]], &Device::Cpu)?;
//! let w = Var::new(&[[[[0.5f32]]]], &Device::Cpu)?;
//! let loss = conv2d(x.as_tensor(), w.as_tensor(), None, ConvSpec::zeros(1, 0))?.sum_all()?;
//! let grads = backward(&loss)?;
//! // d(sum 0.5 x)/dw = sum x.
//! let dw = grads.get(w.as_tensor()).ok_or("no gradient for w")?;
//! assert_eq!(dw.flatten_all()?.to_vec1::<f32>()?, [10.0]);
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```

use std::cell::RefCell;
use std::collections::HashMap;

use candle_core::backprop::GradStore;
use candle_core::{Tensor, TensorId};

use crate::KernelPolicy;

/// Gradients handed over during one [`backward`]: the variable and its summed gradient.
type Collected = HashMap<TensorId, (Tensor, Tensor)>;

thread_local! {
    static COLLECTOR: RefCell<Option<Collected>> = const { RefCell::new(None) };
}

/// Installs an empty collector for its lifetime and puts back the one it replaced (so a
/// `backward` inside a custom op's backward, or an early return, leaves no collector
/// behind).
struct Installed {
    previous: Option<Collected>,
}

impl Installed {
    fn new() -> Self {
        Self { previous: COLLECTOR.with(|c| c.borrow_mut().replace(Collected::new())) }
    }

    /// The gradients collected so far.
    fn take(&mut self) -> Collected {
        COLLECTOR.with(|c| c.borrow_mut().replace(Collected::new())).unwrap_or_default()
    }
}

impl Drop for Installed {
    fn drop(&mut self) {
        let previous = self.previous.take();
        COLLECTOR.with(|c| *c.borrow_mut() = previous);
    }
}

/// The gradients of `loss` with respect to every variable it depends on, as
/// `loss.backward()`, with the fused convolutions' gradients of variables (weights, and
/// inputs that are variables) kept out of candle's zero-and-add accumulation (see the
/// module docs).
pub fn backward(loss: &Tensor) -> crate::Result<GradStore> {
    if !KernelPolicy::current().direct_weight_grads {
        return Ok(loss.backward()?);
    }
    let mut installed = Installed::new();
    let mut grads = loss.backward()?;
    for (_, (var, grad)) in installed.take() {
        let grad = match grads.remove(&var) {
            Some(other) => other.add(&grad)?,
            None => grad,
        };
        grads.insert(&var, grad);
    }
    Ok(grads)
}

/// Gives `grad`, the gradient of `weight` (any leaf a fused op differentiates), to the
/// collector when one is installed and `weight` is a variable; otherwise gives it back,
/// for candle to accumulate.
pub(crate) fn hand_over(weight: &Tensor, grad: Tensor) -> candle_core::Result<Option<Tensor>> {
    if !weight.is_variable() {
        return Ok(Some(grad));
    }
    COLLECTOR.with(|c| {
        let mut collector = c.borrow_mut();
        let Some(collected) = collector.as_mut() else {
            return Ok(Some(grad));
        };
        match collected.remove(&weight.id()) {
            Some((var, sum)) => collected.insert(var.id(), (var, sum.add(&grad)?)),
            None => collected.insert(weight.id(), (weight.clone(), grad)),
        };
        Ok(None)
    })
}
