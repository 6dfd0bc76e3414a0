//! Progress bars on stderr, fed by the library's events.

use allday::run::Event;
use allday::session::Preparation;
use indicatif::{ProgressBar, ProgressStyle};

/// A bar of `total` items labelled `what`.
pub fn bar(total: u64, what: &str) -> ProgressBar {
    let bar = ProgressBar::new(total);
    let style = ProgressStyle::with_template("{msg} [{bar:40}] {pos}/{len} ({per_sec}, eta {eta})")
        .unwrap_or_else(|_| ProgressStyle::default_bar())
        .progress_chars("=> ");
    bar.set_style(style);
    bar.set_message(what.to_string());
    bar
}

/// A progress bar for training runs, fed by the run's events.
pub struct TrainBar {
    pub bar: ProgressBar,
}

impl TrainBar {
    pub fn new() -> Self {
        TrainBar { bar: ProgressBar::hidden() }
    }

    pub fn on(&mut self, event: &Event<'_>) {
        match event {
            Event::Start { first_step, total_steps, .. } => {
                self.bar = bar(*total_steps as u64, "training");
                self.bar.set_position(*first_step as u64);
            }
            Event::Step { report, samples_per_s, .. } => {
                self.bar.set_position(report.step as u64 + 1);
                self.bar.set_message(format!("loss {:.4}, {samples_per_s:.2} samples/s", report.loss));
            }
            Event::Validated(v) => {
                let depth = v.depth.map_or(String::new(), |d| format!(", Abs Rel {:.3}", d.abs_rel));
                self.bar.println(format!("step {}: validation photometric {:.4}{depth}", v.step, v.photometric));
            }
            Event::Checkpointed(path) => self.bar.set_message(format!("saved {}", path.display())),
        }
    }

    pub fn prepare(&mut self, p: &Preparation) {
        match p {
            Preparation::DenoiserStep(step, loss) => {
                self.bar.set_message(format!("denoiser fine-tuning step {} loss {loss:.5}", step + 1));
                self.bar.tick();
            }
            Preparation::Denoised(done, total) => {
                if *done == 1 {
                    self.bar = bar(*total as u64, "preparing the loss images");
                }
                self.bar.set_position(*done as u64);
            }
        }
    }
}
