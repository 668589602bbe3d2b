//! `successrl bench update`: gradient updates per second of the deep agent (critic, actor,
//! temperature and Polyak steps of Appendix A.2) on synthetic data or a dataset
//! (`session.rs`), the checks of a recorded graph against the eager update, optionally
//! against `benches/update_torch.py` doing the same update in the same run.

use crate::error::{CliError, CliResult};
use clap::Args;
use serde::Deserialize;
use session::{Feed, Session, Source};
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use successrl_deep::config::Config;
use successrl_deep::nets::MlpShape;
use successrl_deep::params::NamedTensor;

mod session;

#[derive(Args)]
pub struct UpdateBench {
    /// Value-learning rule.
    #[arg(long, default_value = "psplus")]
    rule: String,
    /// Preset giving the shapes: d4rl, exorl, mt80, pendulum.
    #[arg(long, default_value = "d4rl")]
    preset: String,
    /// Backend: flex (CPU), ndarray, cuda, tch (LibTorch CPU), tch-cuda (LibTorch GPU).
    #[arg(long, default_value = "flex")]
    backend: String,
    /// Override the preset's batch size.
    #[arg(long)]
    batch: Option<usize>,
    /// Override the critic (and actor) width.
    #[arg(long)]
    width: Option<usize>,
    /// Override the critic depth (the actor keeps the preset's).
    #[arg(long)]
    depth: Option<usize>,
    /// Matrix-product precision of the dense layers: f32 or bf16 (agent.matmul_precision).
    #[arg(long, default_value = "f32", value_parser = ["f32", "bf16"])]
    precision: String,
    /// Override the number of bins (HL-Gauss, C51).
    #[arg(long)]
    bins: Option<usize>,
    /// Drop the preset's gradient clip (agent.grad_clip_norm): where a clip engages, the
    /// composed and the multi-tensor optimiser sum its norm in different orders.
    #[arg(long)]
    no_grad_clip: bool,
    /// Peak dense bf16 throughput of the device in TFLOP/s, for the FLOP-limit ratio
    /// (989: H100 SXM; H200 the same).
    #[arg(long, default_value_t = 989.0)]
    peak_tflops: f64,
    /// Observation and action widths of the synthetic data (HalfCheetah's by default).
    #[arg(long, default_value_t = 17)]
    obs_dim: usize,
    /// See --obs-dim.
    #[arg(long, default_value_t = 6)]
    action_dim: usize,
    /// Record the update as a device graph and replay it (agent.capture_update), then
    /// check the result against the same updates issued eagerly.
    #[arg(long)]
    capture: bool,
    /// Seeds trained together as one population agent (population mode: every seed's
    /// networks batched into the same products); throughput is then also given in
    /// seed-updates/s.
    #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u64).range(1..))]
    seeds: u64,
    /// Untimed updates first (kernel compilation and autotuning on GPU); the first is
    /// also reported alone (the cold start). With --capture, at least the updates the
    /// agent issues eagerly before it records, plus the recording.
    #[arg(long, default_value_t = 3)]
    warmup: usize,
    /// With --capture: check the graph against the eager update on fresh sessions of
    /// this many updates after the warm-up (default: the timed ones, all repeats), so a
    /// slow eager path at a large preset need not repeat the whole timed run twice.
    #[arg(long)]
    check_updates: Option<usize>,
    /// Timed updates.
    #[arg(long, default_value_t = 20)]
    updates: usize,
    /// Runs of --updates timed updates after the warm-up; the rate is their median (the
    /// PyTorch reference repeats the same way).
    #[arg(long, default_value_t = 1)]
    repeats: usize,
    /// Draw the batches from this dataset (`successrl data import` or `data synth`) as a
    /// training run does (uniformly over its transitions, memory-mapped), and also time
    /// the same agent on batches drawn before the timer: the loop's rate against the bare
    /// update's. Its widths replace --obs-dim and --action-dim; multitask data (MT80)
    /// trains the multitask agent of --suite's set --tasks.
    #[arg(long)]
    data: Option<PathBuf>,
    /// Suite of a multitask --data.
    #[arg(long, default_value = "mt80")]
    suite: String,
    /// Task set of a multitask --data (as `train --tasks`).
    #[arg(long, default_value = "all")]
    tasks: String,
    /// Draw each batch only after the previous update's results are read (the host
    /// idles the device while it samples), instead of while the device runs it, as the
    /// training loop does.
    #[arg(long)]
    serial: bool,
    /// Also time benches/update_torch.py with this Python (PyTorch CPU reference).
    #[arg(long)]
    python: Option<PathBuf>,
    /// CPU threads for PyTorch (flex runs on one).
    #[arg(long, default_value_t = 1)]
    torch_threads: usize,
}

#[derive(Deserialize)]
struct TorchTiming {
    updates_per_s: f64,
    torch: String,
}

pub fn run(args: &UpdateBench) -> CliResult {
    for (flag, v) in [
        ("--updates", args.updates),
        ("--repeats", args.repeats),
        ("--obs-dim", args.obs_dim),
        ("--action-dim", args.action_dim),
        ("--seeds", args.seeds as usize),
        ("--torch-threads", args.torch_threads),
        ("--check-updates", args.check_updates.unwrap_or(1)),
    ] {
        if v == 0 {
            return Err(CliError::new(format!("{flag} must be at least 1")));
        }
    }
    if !(args.peak_tflops > 0.0 && args.peak_tflops.is_finite()) {
        return Err(CliError::new(format!(
            "--peak-tflops {} must be positive and finite",
            args.peak_tflops
        )));
    }
    if args.data.is_some() && args.python.is_some() {
        return Err(CliError::new(
            "--data with --python: benches/update_torch.py trains no multitask agent and \
             reads no dataset; compare with PyTorch without --data",
        ));
    }
    let mut config = Config::preset(&args.preset).map_err(CliError)?;
    config.agent.rule = args.rule.parse().map_err(CliError)?;
    let a = &mut config.agent;
    if let Some(b) = args.batch {
        a.batch_size = b;
    }
    if let Some(w) = args.width {
        a.critic.width = w;
        a.actor.width = w;
    }
    if let Some(d) = args.depth {
        a.critic.depth = d;
    }
    if let Some(k) = args.bins {
        a.bins = k;
    }
    if args.no_grad_clip {
        a.grad_clip_norm = None;
    }
    // The presets' `auto` would pick by backend; the benchmark's flag says it outright.
    a.matmul_precision = match args.precision.as_str() {
        "bf16" => successrl_deep::config::MatmulPrecision::Bf16,
        _ => successrl_deep::config::MatmulPrecision::F32,
    };
    if a.rule == "psplus-beta" {
        a.n_step = 1;
    }
    config.validate().map_err(CliError)?;
    let feed = Feed::of(args, &config)?;
    let spec = &feed.spec;
    config
        .check_memory(spec.obs_dim, spec.action_dim)
        .map_err(CliError)?;
    let a = &config.agent;
    let device = successrl_deep::backend::device(&args.backend).map_err(CliError)?;
    let seeds = args.seeds as usize;
    // Timed updates must all be replays: the eager ones before the recording, and the
    // recording itself, belong to the warm-up.
    let warmup = match args.capture {
        true => args
            .warmup
            .max(successrl_deep::capture::UPDATES_BEFORE_RECORDING + 1),
        false => args.warmup,
    };
    let mut run = Session::new(&config, &feed, Source::Drawn, &device, args.capture, seeds)?;
    let (cold_s, warmup_s, rates) = run.timed(warmup, args.updates, args.repeats)?;
    let ups = super::median(rates.clone());
    let shape = |s: MlpShape| format!("{}x{}", s.width, s.depth);
    println!(
        "rule {} preset {} backend {} ({} matmuls, {} dense layers, {} LayerNorm, {} optimiser): batch {}, critics {}x{}, actor {}, n-step {}",
        a.rule,
        args.preset,
        args.backend,
        args.precision,
        successrl_deep::dense::in_effect(&device).name(),
        successrl_deep::layer_norm::in_effect(&device).name(),
        successrl_deep::multi_tensor::in_effect(&device).name(),
        a.batch_size,
        a.critics,
        shape(a.critic),
        shape(a.actor),
        a.n_step
    );
    println!(
        "successrl  {ups:>10.2} updates/s  ({warmup} warm-up updates took {warmup_s:.1} s{})",
        match warmup > args.warmup {
            true => format!("; --warmup {} raised for the recording", args.warmup),
            false => String::new(),
        }
    );
    println!(
        "cold start {cold_s:>10.2} s  (the process's first update: kernel compilation, and \
         autotuning where the build has it; cold only with an empty kernel cache)"
    );
    if rates.len() > 1 {
        let each: Vec<String> = rates.iter().map(|r| format!("{r:.2}")).collect();
        println!(
            "repeats    {} updates/s ({} runs of {} updates; the median above)",
            each.join(", "),
            rates.len(),
            args.updates
        );
    }
    if seeds > 1 {
        println!(
            "population {:>10.2} seed-updates/s  ({seeds} seeds in one agent)",
            ups * seeds as f64
        );
    }
    if let Some(data) = &args.data {
        // The same agent on batches drawn before the timer: the update without sampling.
        let mut bare = Session::new(
            &config,
            &feed,
            Source::Predrawn,
            &device,
            args.capture,
            seeds,
        )?;
        let bare_ups = super::median(bare.timed(warmup, args.updates, args.repeats)?.2);
        drop(bare);
        println!(
            "sampling   {ups:>10.2} updates/s with batches drawn from {} {} ({:.1}% of the \
             {bare_ups:.2} on batches drawn before the timer)",
            data.display(),
            match args.serial {
                true => "after each update's read (--serial)",
                false => "while the device runs the previous update",
            },
            100.0 * ups / bare_ups
        );
    }
    let outputs = successrl_deep::agent::resolve_rule(a, spec)
        .map_err(CliError)?
        .outputs();
    let flops = update_flops(&config, spec.obs_dim, spec.action_dim, outputs) * seeds as f64;
    let limit = args.peak_tflops * 1e12 / flops;
    println!(
        "model      {:>10.2} GFLOP/update; at {} TFLOP/s the FLOP limit is {limit:.0} updates/s \
         (successrl at {:.3}% of it)",
        flops / 1e9,
        args.peak_tflops,
        100.0 * ups / limit
    );
    if args.capture {
        // The same updates (same seed, batches and noise) issued one by one, twice: the
        // second eager run is the control for how far two runs drift without a graph
        // (non-deterministic kernels; under Adam a near-zero gradient element moves ±lr
        // whatever its size, so max-element distances alone can mislead).
        // Each session is dropped after its snapshot (one extra agent on the device at a time).
        // With --check-updates the graph side is a fresh, shorter session too.
        let (graph, updates, repeats) = match args.check_updates {
            None => (run.agent.snapshot(), args.updates, args.repeats),
            Some(n) => {
                drop(run);
                let mut s = Session::new(&config, &feed, Source::Drawn, &device, true, seeds)?;
                s.timed(warmup, n, 1)?;
                (s.agent.snapshot(), n, 1)
            }
        };
        let (start, eager_ups, eager, norms) = {
            let mut s = Session::new(&config, &feed, Source::Drawn, &device, false, seeds)?;
            let start = s.agent.snapshot();
            let (_, _, rates) = s.timed(warmup, updates, repeats)?;
            (
                start,
                super::median(rates),
                s.agent.snapshot(),
                s.critic_norms,
            )
        };
        // Whether the clip engaged: where it does, the composed and the multi-tensor
        // optimiser sum the norm in different orders (see the optimiser line).
        if let Some(clip) = config.agent.grad_clip_norm {
            let over = norms.iter().filter(|&&n| n > clip).count();
            println!(
                "clip       the critic's gradient norm exceeded {clip} in {over} of {} eager \
                 updates (median {:.3})",
                norms.len(),
                super::median(norms.clone())
            );
        }
        let control = {
            let mut s = Session::new(&config, &feed, Source::Drawn, &device, false, seeds)?;
            s.timed(warmup, updates, repeats)?;
            s.agent.snapshot()
        };
        // Each fused operation in effect against burn's composed one, both eager: the
        // distance that implementation's rounding makes (the dense layers' products sum in
        // another order; the optimiser's kernels round as the composed step does).
        let composed_run = |choice: &successrl_deep::implementation::Choice, fused: bool| {
            use successrl_deep::implementation::Implementation;
            if !fused {
                return Ok(None);
            }
            choice.select(Implementation::Composed);
            let composed = (|| -> Result<_, CliError> {
                let mut s = Session::new(&config, &feed, Source::Drawn, &device, false, seeds)?;
                s.timed(warmup, updates, repeats)?;
                Ok(s.agent.snapshot())
            })();
            choice.select(Implementation::Fused);
            composed.map(Some)
        };
        let fused = successrl_deep::implementation::Implementation::Fused;
        use successrl_deep::{dense, multi_tensor};
        let dense = composed_run(&dense::CHOICE, dense::in_effect(&device) == fused)?;
        let optimiser = composed_run(
            &multi_tensor::CHOICE,
            multi_tensor::in_effect(&device) == fused,
        )?;
        println!("eager      {eager_ups:>10.2} updates/s  (the same updates, issued one by one)");
        let d = |a: &[NamedTensor], b: &[NamedTensor]| distances(a, b, &start);
        if let Some(composed) = &dense {
            let (max, rel) = d(composed, &eager);
            println!(
                "dense      after {} updates, cuBLASLt vs burn's products (both eager): max |Δθ| \
                 {max:.3e}, ‖Δθ‖/‖θ_eager − θ₀‖ {rel:.3e}",
                warmup + updates * repeats
            );
        }
        if let Some(composed) = &optimiser {
            let (max, rel) = d(composed, &eager);
            println!(
                "optimiser  after {} updates, multi-tensor kernels vs burn's operations (both \
                 eager): max |Δθ| {max:.3e}, ‖Δθ‖/‖θ_eager − θ₀‖ {rel:.3e}",
                warmup + updates * repeats
            );
        }
        let ((max, rel), (cmax, crel)) = (d(&graph, &eager), d(&control, &eager));
        println!(
            "capture    after {} updates, graph vs eager: max |Δθ| {max:.3e}, ‖Δθ‖/‖θ_eager − θ₀‖ \
             {rel:.3e}; eager vs eager (control): {cmax:.3e}, {crel:.3e}; graph/eager {:.2}×",
            warmup + updates * repeats,
            ups / eager_ups
        );
    }
    if let Some(py) = &args.python {
        let t = torch(py, args, &config)?;
        println!(
            "pytorch    {:>10.2} updates/s  (torch {}, {} thread(s))",
            t.updates_per_s, t.torch, args.torch_threads
        );
        match seeds {
            1 => println!("ratio successrl/pytorch: {:.2}", ups / t.updates_per_s),
            _ => println!(
                "ratio successrl seed-updates/s ({seeds} seeds) / pytorch updates/s (1 seed): {:.2}",
                ups * seeds as f64 / t.updates_per_s
            ),
        }
    }
    Ok(ExitCode::SUCCESS)
}

/// The largest elementwise difference between two snapshots `a` and `b`, and the norm of
/// their difference relative to the norm of `b`'s change from `start`.
fn distances(a: &[NamedTensor], b: &[NamedTensor], start: &[NamedTensor]) -> (f64, f64) {
    let pairs = |x: &[NamedTensor], y: &[NamedTensor]| -> Vec<f64> {
        x.iter()
            .zip(y)
            .flat_map(|(p, q)| p.values.iter().zip(&q.values))
            .map(|(u, v)| *u as f64 - *v as f64)
            .collect()
    };
    let (diff, travel) = (pairs(a, b), pairs(b, start));
    let norm = |v: &[f64]| v.iter().map(|x| x * x).sum::<f64>().sqrt();
    let max = diff.iter().fold(0.0, |m, x| x.abs().max(m));
    (max, norm(&diff) / norm(&travel))
}

/// Matrix-multiply FLOPs of one update (2 per multiply-add; LayerNorm, activations and
/// the optimiser are ignored): with `C` and `P` the multiply-adds of one critic and of
/// the actor per row, the target pass costs `P + N·C` (next actions, target critics), the
/// critic step `3·N·C` (forward, then gradients w.r.t. inputs and weights), the actor
/// step `3·P` for the actor and `2·N·C` through the frozen critics (forward, input
/// gradients): `B · (4·P + 6·N·C)` in all.
fn update_flops(config: &Config, obs: usize, act: usize, outputs: usize) -> f64 {
    let a = &config.agent;
    let macs = |inputs: usize, s: MlpShape, out: usize| {
        (inputs * s.width + (s.hidden_layers() - 1) * s.width * s.width + s.width * out) as f64
    };
    let critic = macs(obs + act, a.critic, outputs);
    let actor = macs(obs, a.actor, 2 * act);
    2.0 * a.batch_size as f64 * (4.0 * actor + 6.0 * a.critics as f64 * critic)
}

fn torch(py: &Path, args: &UpdateBench, config: &Config) -> Result<TorchTiming, CliError> {
    let a = &config.agent;
    if !["td", "psplus", "psplus-log", "hl-gauss", "c51"].contains(&a.rule.name()) {
        return Err(CliError::new(format!(
            "benches/update_torch.py has no {} head (td, psplus, psplus-log, hl-gauss, c51)",
            a.rule
        )));
    }
    let script = concat!(env!("CARGO_MANIFEST_DIR"), "/benches/update_torch.py");
    let s = |x: usize| x.to_string();
    let flags = [
        ("--rule", a.rule.to_string()),
        ("--batch", s(a.batch_size)),
        ("--width", s(a.critic.width)),
        ("--depth", s(a.critic.depth)),
        ("--actor-width", s(a.actor.width)),
        ("--actor-depth", s(a.actor.depth)),
        ("--critics", s(a.critics)),
        ("--bins", s(a.bins)),
        ("--obs-dim", s(args.obs_dim)),
        ("--action-dim", s(args.action_dim)),
        ("--warmup", s(args.warmup)),
        ("--updates", s(args.updates)),
        ("--repeats", s(args.repeats)),
        ("--threads", s(args.torch_threads)),
        ("--n-step", s(a.n_step)),
    ];
    let mut argv: Vec<String> = flags
        .into_iter()
        .flat_map(|(f, v)| [f.to_string(), v])
        .collect();
    // Equal work: the same n-step targets and gradient clipping as the agent's config.
    if let Some(c) = a.grad_clip_norm {
        argv.extend(["--grad-clip".to_string(), c.to_string()]);
    }
    super::reference_json(py, script, &argv)
}
