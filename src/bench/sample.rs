//! `successrl bench sample`: batches per second drawn from a multitask dataset (MT80's
//! batch 4096, 4-step segments) and the process's resident memory, so that sampling can
//! be compared with the update rate and checked not to grow with the dataset (the data
//! is memory-mapped; only per-episode indices are built).

use crate::error::{CliError, CliResult};
use clap::Args;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Instant;
use successrl_deep::dataset::Dataset;
use successrl_deep::replay;
use successrl_deep::task_set::TaskSet;

#[derive(Args)]
pub struct SampleBench {
    /// A multitask dataset (`successrl data import --format tdmpc2` or `data synth`).
    #[arg(long)]
    data: PathBuf,
    /// Task set of the suite (as `train --tasks`).
    #[arg(long, default_value = "all")]
    tasks: String,
    /// Suite of --tasks.
    #[arg(long, default_value = "mt80")]
    suite: String,
    /// Rows per batch (the mt80 preset's 4096).
    #[arg(long, default_value_t = 4096)]
    batch: usize,
    /// Segment length (the mt80 preset's n = 4).
    #[arg(long, default_value_t = 4)]
    n_step: usize,
    /// Timed batches per sampler (after 3 untimed).
    #[arg(long, default_value_t = 50)]
    batches: usize,
}

/// `VmRSS` and `RssAnon` of this process in MB (Linux; `None` elsewhere).
fn resident_mb() -> Option<(f64, f64)> {
    let status = std::fs::read_to_string("/proc/self/status").ok()?;
    let field = |name: &str| -> Option<f64> {
        let line = status.lines().find(|l| l.starts_with(name))?;
        let kb: f64 = line.split_whitespace().nth(1)?.parse().ok()?;
        Some(kb / 1024.0)
    };
    Some((field("VmRSS:")?, field("RssAnon:")?))
}

pub fn run(args: &SampleBench) -> CliResult {
    if args.batch == 0 || args.n_step == 0 || args.batches == 0 {
        return Err(CliError::new(
            "--batch, --n-step and --batches must be positive",
        ));
    }
    // Each batch row holds n-step segments of observations, actions and rewards (f32).
    successrl_tabular::memory::check(
        &format!("--batch {} --n-step {}", args.batch, args.n_step),
        successrl_tabular::memory::product(&[args.batch, args.n_step, 4, 16]),
    )
    .map_err(CliError)?;
    let set = TaskSet::parse(&args.suite, &args.tasks).map_err(CliError)?;
    let opened = Instant::now();
    let data = Dataset::open(&args.data).map_err(CliError)?;
    let transitions = data.meta.transitions;
    let data = set.select(data).map_err(CliError)?;
    let open_s = opened.elapsed().as_secs_f64();
    println!(
        "{}: {transitions} transitions, {} tasks; opened and indexed in {open_s:.2} s",
        args.data.display(),
        set.tasks.len()
    );
    let mut rng = ChaCha8Rng::seed_from_u64(0);
    for sampler in ["uniform", "stratified"] {
        let draw = |rng: &mut ChaCha8Rng| match sampler {
            "uniform" => replay::sample(&data, args.batch, args.n_step, rng),
            _ => data.sample_stratified(args.batch, args.n_step, rng),
        };
        for _ in 0..3 {
            std::hint::black_box(draw(&mut rng));
        }
        let mut times = Vec::with_capacity(args.batches);
        for _ in 0..args.batches {
            let t = Instant::now();
            std::hint::black_box(draw(&mut rng));
            times.push(t.elapsed().as_secs_f64());
        }
        times.sort_by(f64::total_cmp);
        let median = times[times.len() / 2];
        let rss = resident_mb().map_or("-".into(), |(rss, anon)| {
            format!("RSS {rss:.0} MB (anonymous {anon:.0} MB)")
        });
        println!(
            "{sampler:>10}: {:.1} batches/s of {} × {}-step segments (median of {}), {rss}",
            1.0 / median,
            args.batch,
            args.n_step,
            args.batches
        );
    }
    Ok(ExitCode::SUCCESS)
}
