//! `allday_ops::backward` against candle's `Tensor::backward`: the same gradient for every
//! variable, where the fused convolutions hand their weight gradients over and where they
//! cannot (a weight that is not a variable), with a weight used twice and a weight that
//! candle's own ops also differentiate.

use allday_ops::RandomTensors;
use allday_ops::{ConvPadding, ConvSpec, KernelPolicy, SeededRng, backward, conv2d, conv2d_elu};
use allday_testkit::assert_close;
use candle_core::backprop::GradStore;
use candle_core::{DType, Device, Tensor, Var};

struct Graph {
    x: Var,
    /// Used by two convolutions and by a weight-decay term.
    shared: Var,
    /// A convolution with bias and ELU.
    w_elu: Var,
    bias: Var,
    /// Enters a convolution scaled, so the convolution's weight is not a variable.
    scaled: Var,
}

impl Graph {
    fn new() -> Graph {
        let mut rng = SeededRng::new(11);
        let mut var = |shape: &[usize]| {
            Var::from_tensor(&rng.normal(shape, 0.0, 0.5, DType::F32, &Device::Cpu).unwrap()).unwrap()
        };
        Graph {
            x: var(&[2, 4, 9, 11]),
            shared: var(&[4, 4, 3, 3]),
            w_elu: var(&[6, 4, 3, 3]),
            bias: var(&[6]),
            scaled: var(&[5, 6, 1, 1]),
        }
    }

    fn vars(&self) -> [(&str, &Var); 5] {
        [
            ("x", &self.x),
            ("shared", &self.shared),
            ("w_elu", &self.w_elu),
            ("bias", &self.bias),
            ("scaled", &self.scaled),
        ]
    }

    /// A scalar loss that reaches every variable.
    fn loss(&self) -> allday_ops::Result<Tensor> {
        let same = ConvSpec::zeros(1, 1);
        let a = conv2d(self.x.as_tensor(), self.shared.as_tensor(), None, same)?;
        let b =
            conv2d(&a, self.shared.as_tensor(), None, ConvSpec { stride: 2, padding: 1, mode: ConvPadding::Reflect })?;
        let c = conv2d_elu(&b, self.w_elu.as_tensor(), Some(self.bias.as_tensor()), same, 1.0)?;
        let d = conv2d(&c, &(self.scaled.as_tensor() * 1.5)?, None, ConvSpec::zeros(1, 0))?;
        let decay = (self.shared.as_tensor().sqr()?.sum_all()? * 0.1)?;
        Ok((d.sqr()?.mean_all()? + a.mean_all()? + decay)?.sum_all()?)
    }
}

fn assert_same(got: &GradStore, want: &GradStore, graph: &Graph) {
    for (name, var) in graph.vars() {
        let g = got.get(var.as_tensor()).unwrap_or_else(|| panic!("{name}: no gradient"));
        let w = want.get(var.as_tensor()).unwrap_or_else(|| panic!("{name}: no reference gradient"));
        assert_close(g, w, 1e-5, name).unwrap();
    }
}

#[test]
fn hands_over_the_same_gradients_as_candle() {
    let graph = Graph::new();
    let want = graph.loss().unwrap().backward().unwrap();
    let got = backward(&graph.loss().unwrap()).unwrap();
    assert_same(&got, &want, &graph);
    // And nothing else: no entry for a tensor candle's store does not have.
    assert_eq!(got.get_ids().count(), want.get_ids().count());
}

#[test]
fn leaves_no_collector_behind() {
    let graph = Graph::new();
    backward(&graph.loss().unwrap()).unwrap();
    // A plain backward afterwards still sees every weight's gradient.
    let plain = graph.loss().unwrap().backward().unwrap();
    for (name, var) in graph.vars() {
        assert!(plain.get(var.as_tensor()).is_some(), "{name}: gradient lost to a stale collector");
    }
}

#[test]
fn the_policy_restores_candles_accumulation() {
    let graph = Graph::new();
    let want = graph.loss().unwrap().backward().unwrap();
    let candle = KernelPolicy { direct_weight_grads: false, ..KernelPolicy::default() };
    let got = candle.scope(|| backward(&graph.loss().unwrap()));
    assert_same(&got.unwrap(), &want, &graph);
}
