//! Per-shape timing of the fused convolution: every convolution of the ResNet-18 encoder at
//! [4,3,96,320] and of the decoder, forward and forward + backward, in ms and GFLOP/s
//! (fastest of N runs, or the median with CONV_MEDIAN set). The PyTorch counterpart is `benches/pytorch/conv_shapes.py`; run
//! them by turns. A profiling aid.
//!
//! `cargo run --release --example conv_shapes [runs] [all|label,label,..] [KERNEL_POLICY]`
//!
//! The optional kernel policy is `allday::ops::KernelPolicy`'s text form, e.g.
//! `direct=off` or `tiling=65536/64` (what `benches/ab_conv_shapes.py` passes).
use allday::ops::{ConvSpec, SeededRng, conv2d};
use allday_ops::RandomTensors;
use candle_core::{DType, Device, Var};
use std::time::Instant;

fn median_ms(mut f: impl FnMut(), runs: usize) -> f64 {
    f();
    let mut t: Vec<f64> = (0..runs)
        .map(|_| {
            let t0 = Instant::now();
            f();
            t0.elapsed().as_secs_f64() * 1e3
        })
        .collect();
    t.sort_by(f64::total_cmp);
    // The fastest run: this VM's interference only ever adds time.
    if std::env::var_os("CONV_MEDIAN").is_some() { t[runs / 2] } else { t[0] }
}

/// (label, batch, cin, h, w, cout, k, stride, padding, input needs a gradient)
type ConvCase = (&'static str, usize, usize, usize, usize, usize, usize, usize, usize, bool);

const SHAPES: &[ConvCase] = &[
    ("bench3x3", 4, 64, 48, 160, 64, 3, 1, 1, true),
    ("stem7x7", 4, 3, 96, 320, 64, 7, 2, 3, false),
    ("l1_3x3", 4, 64, 24, 80, 64, 3, 1, 1, true),
    ("l2_3x3s2", 4, 64, 24, 80, 128, 3, 2, 1, true),
    ("l2_1x1s2", 4, 64, 24, 80, 128, 1, 2, 0, true),
    ("l2_3x3", 4, 128, 12, 40, 128, 3, 1, 1, true),
    ("l3_3x3s2", 4, 128, 12, 40, 256, 3, 2, 1, true),
    ("l3_3x3", 4, 256, 6, 20, 256, 3, 1, 1, true),
    ("l4_3x3s2", 4, 256, 6, 20, 512, 3, 2, 1, true),
    ("l4_3x3", 4, 512, 3, 10, 512, 3, 1, 1, true),
    ("l4_1x1s2", 4, 256, 6, 20, 512, 1, 2, 0, true),
    // The encoder at inference, [1,3,192,640], where its rows are 64 columns or wider.
    ("e_stem", 1, 3, 192, 640, 64, 7, 2, 3, false),
    ("e_l1", 1, 64, 48, 160, 64, 3, 1, 1, true),
    ("e_l2s2", 1, 64, 48, 160, 128, 3, 2, 1, true),
    ("e_l2ds", 1, 64, 48, 160, 128, 1, 2, 0, true),
    ("e_l2", 1, 128, 24, 80, 128, 3, 1, 1, true),
    // The encoders at the training step's B=4 320x192 (depth stem 3 channels, pose stem 6).
    ("t_stem", 4, 3, 192, 320, 64, 7, 2, 3, false),
    ("t_pstem", 4, 6, 192, 320, 64, 7, 2, 3, false),
    ("t1_3x3", 4, 64, 48, 80, 64, 3, 1, 1, true),
    ("t2_3x3s2", 4, 64, 48, 80, 128, 3, 2, 1, true),
    ("t2_1x1s2", 4, 64, 48, 80, 128, 1, 2, 0, true),
    ("t2_3x3", 4, 128, 24, 40, 128, 3, 1, 1, true),
    ("t3_3x3s2", 4, 128, 24, 40, 256, 3, 2, 1, true),
    // ResNet's deep layers at 320x192 (weights large against the pixels).
    ("t3_3x3", 4, 256, 12, 20, 256, 3, 1, 1, true),
    ("t4_3x3s2", 4, 256, 12, 20, 512, 3, 2, 1, true),
    ("t4_3x3", 4, 512, 6, 10, 512, 3, 1, 1, true),
    // The depth decoder at [1,3,192,640] (reflection padding, bias): level, block.
    ("d4_0", 1, 512, 6, 20, 256, 3, 1, 1, true),
    ("d4_1", 1, 512, 12, 40, 256, 3, 1, 1, true),
    ("d3_0", 1, 256, 12, 40, 128, 3, 1, 1, true),
    ("d3_1", 1, 256, 24, 80, 128, 3, 1, 1, true),
    ("d2_0", 1, 128, 24, 80, 64, 3, 1, 1, true),
    ("d2_1", 1, 128, 48, 160, 64, 3, 1, 1, true),
    ("d1_0", 1, 64, 48, 160, 32, 3, 1, 1, true),
    ("d1_1", 1, 96, 96, 320, 32, 3, 1, 1, true),
    ("d0_0", 1, 32, 96, 320, 16, 3, 1, 1, true),
    ("d0_1", 1, 16, 192, 640, 16, 3, 1, 1, true),
    ("disp0", 1, 16, 192, 640, 1, 3, 1, 1, true),
];

fn main() -> Result<(), Box<dyn std::error::Error>> {
    // SAFETY: first thing in the process, before any thread exists.
    #[allow(unsafe_code)]
    unsafe {
        allday::threads::configure_cpu_process()
    };
    let policy: allday::ops::KernelPolicy = std::env::args().nth(3).unwrap_or_default().parse()?;
    policy.scope(time_shapes)
}

fn time_shapes() -> Result<(), Box<dyn std::error::Error>> {
    let runs: usize = std::env::args().nth(1).map_or(Ok(20), |s| s.parse())?;
    let dev = Device::Cpu;
    let mut rng = SeededRng::new(1);
    let (mut tf, mut tb) = (0.0, 0.0);
    let only = std::env::args().nth(2).filter(|o| o != "all");
    for &(label, b, c, h, w, co, k, s, p, track) in SHAPES {
        if only.as_deref().is_some_and(|o| !o.split(',').any(|l| l == label)) {
            continue;
        }
        let x = rng.uniform((b, c, h, w), -1.0, 1.0, DType::F32, &dev)?;
        let wt = rng.uniform((co, c, k, k), -0.05, 0.05, DType::F32, &dev)?;
        let (xv, wv) = (Var::from_tensor(&x)?, Var::from_tensor(&wt)?);
        let bv = Var::from_tensor(&rng.uniform(co, 0.0, 0.1, DType::F32, &dev)?)?;
        let bias = label.starts_with('d').then(|| bv.as_tensor());
        // The decoder's convolutions (labels "d..."/"disp...") pad by reflection.
        let spec = if label.starts_with('d') { ConvSpec::reflect(p) } else { ConvSpec::zeros(s, p) };
        let (ho, wo) = ((h + 2 * p - k) / s + 1, (w + 2 * p - k) / s + 1);
        let gf = 2.0 * (b * co * c * k * k * ho * wo) as f64 / 1e9;
        let fwd = median_ms(|| drop(conv2d(&x, &wt, bias, spec).unwrap()), runs);
        let xin = if track { xv.as_tensor().clone() } else { x.clone() };
        let bwd = median_ms(
            || {
                let y = conv2d(&xin, wv.as_tensor(), bias, spec).unwrap();
                drop(allday::ops::backward(&y.sum_all().unwrap()).unwrap())
            },
            runs,
        );
        let wgrad_only = median_ms(
            || {
                let y = conv2d(&x, wv.as_tensor(), bias, spec).unwrap();
                drop(allday::ops::backward(&y.sum_all().unwrap()).unwrap())
            },
            runs,
        );
        let passes = if track { 3.0 } else { 2.0 };
        tf += fwd;
        tb += bwd;
        println!(
            "{label:10} fwd {fwd:7.3} ms {:6.1} GF/s | wgrad {:7.3} ms | igrad {:7.3} ms | fwdbwd {bwd:7.3} ms {:6.1} GF/s",
            gf / fwd * 1e3,
            wgrad_only - fwd,
            bwd - wgrad_only,
            passes * gf / bwd * 1e3
        );
    }
    println!("total fwd {tf:.2} ms fwdbwd {tb:.2} ms");
    Ok(())
}
