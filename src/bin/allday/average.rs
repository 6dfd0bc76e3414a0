//! `allday average`: the weight average of checkpoints of one run.

use std::path::PathBuf;

#[derive(clap::Args)]
pub struct AverageArgs {
    /// The new checkpoint folder (must not exist).
    #[arg(long)]
    out: PathBuf,
    /// Checkpoint folders of one configuration (at least two), e.g. a run's last ones.
    #[arg(required = true, num_args = 2..)]
    checkpoints: Vec<PathBuf>,
}

pub fn run(args: AverageArgs) -> anyhow::Result<()> {
    allday::average::average_checkpoints(&args.checkpoints, &args.out)?;
    eprintln!("wrote the average of {} checkpoints to {}", args.checkpoints.len(), args.out.display());
    Ok(())
}
