//! Frames per second of the renderer with all ground truth, by day and by night, at 192x96
//! and 640x384, without and with motion blur. Each measured iteration is one frame of a long
//! sequence (steady state: the look-ahead frame is already rendered).

use allday_synth::config::BlurConfig;
use allday_synth::{Condition, Sequence, SynthConfig};
use criterion::{Criterion, criterion_group, criterion_main};
use std::time::{Duration, Instant};

fn bench_render(c: &mut Criterion) {
    let mut group = c.benchmark_group("synth_frame");
    group.sample_size(10).warm_up_time(Duration::from_millis(500)).measurement_time(Duration::from_secs(4));
    for (width, height) in [(192usize, 96usize), (640, 384)] {
        for condition in [Condition::Day, Condition::Night] {
            for blur in [false, true] {
                let name = format!("{condition}_{width}x{height}{}", if blur { "_blur" } else { "" });
                group.bench_function(&name, |b| {
                    b.iter_custom(|iters| {
                        let config = SynthConfig {
                            condition,
                            width,
                            height,
                            frames: iters as usize + 1,
                            motion_blur: BlurConfig { enabled: blur, ..Default::default() },
                            ..Default::default()
                        };
                        let sequence = Sequence::new(&config).unwrap();
                        let mut frames = sequence.frames();
                        frames.next(); // renders frames 0 and 1
                        let start = Instant::now();
                        for f in frames {
                            std::hint::black_box(f.depth.data[0]);
                        }
                        start.elapsed()
                    })
                });
            }
        }
    }
    group.finish();
}

criterion_group!(benches, bench_render);
criterion_main!(benches);
