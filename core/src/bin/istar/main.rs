//! `istar`: the command line of istar-rs.
use clap::{Args, Parser, Subcommand};
use istar_core::sim::episode::{run_episode, Decision, Episode, EpisodeConfig, ExpertPolicy};
use istar_core::sim::tasks::{ObjectName, TaskSpec, Variant};
use istar_core::sim::world::Background;
use istar_core::sim::World;
use std::path::PathBuf;
use std::process::ExitCode;

mod bench_cmd;
mod demo_cmd;
mod model_cmd;
mod sim_cmd;
mod train_cmd;
mod ur3_cmd;
mod ur3_faults;
mod vima_cmd;

#[derive(Parser)]
#[command(name = "istar", version, about = "iSTAR: structured task reasoning for VLA policies, with a tabletop UR3 simulator")]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// The tabletop simulator: run the scripted expert, draw pictures, measure speed.
    #[command(subcommand)]
    Sim(SimCommand),
    /// The model: configuration and parameter counts.
    #[command(subcommand)]
    Model(ModelCommand),
    /// Train methods on the expert's demonstrations (progress bar, checkpoints, metrics, plots).
    Train(train_cmd::TrainArgs),
    /// Evaluate trained weights in closed loop on held-out seeds and write a report.
    Eval(train_cmd::EvalArgs),
    /// Play one episode of trained weights beside the expert: per query, the subtask the scene
    /// needs, the tool's pose, and the motion of the policy's chunk and of the expert's.
    Trace(train_cmd::TraceArgs),
    /// Time policy queries (batch 1 by component, batch 64), a training step and the simulator;
    /// `--describe` prints the full model description.
    Bench(bench_cmd::BenchArgs),
    /// The browser demo: build the wasm and serve the page on 127.0.0.1 (prints the URL).
    Demo(demo_cmd::DemoArgs),
    /// The UR3: serve a virtual UR3 over RTDE, run a policy on an RTDE host, time the control loop.
    #[command(subcommand)]
    Ur3(ur3_cmd::Ur3Command),
    /// The VIMA-style multimodal-prompt suite: the oracle's success per task and level.
    #[command(subcommand)]
    Vima(vima_cmd::VimaCommand),
}

#[derive(Subcommand)]
enum ModelCommand {
    /// Parameter counts by component for every method and size.
    Info {
        /// Print one JSON document (with each full configuration) instead of the table.
        #[arg(long)]
        json: bool,
    },
    /// Write a weight file again in another precision (f32, f16, or int8-block32: 8-bit
    /// integers with one scale per 32 elements, what `istar eval --quantize int8-block32`
    /// measures); prints both sizes.
    Convert {
        /// The weight file to read (any precision).
        #[arg(long)]
        weights: std::path::PathBuf,
        /// Where to write it (written beside it and renamed into place).
        #[arg(long)]
        out: std::path::PathBuf,
        /// The precision to write.
        #[arg(long, default_value = "int8-block32")]
        to: String,
    },
}

#[derive(Subcommand)]
enum SimCommand {
    /// Run the scripted expert on seeded episodes and print the success table.
    Expert(ExpertArgs),
    /// Run one seeded expert episode and write pictures of it (scene views and a frame strip).
    Render(RenderArgs),
    /// Measure physics steps per second and expert episodes per second.
    Bench(BenchArgs),
}

/// Which task to run, and the choices the seed would otherwise make.
#[derive(Args, Clone)]
struct TaskArgs {
    /// Task variant (open-lid, close-lid, stack, pour-cup-to-cup, pour-cup-to-container,
    /// place-and-close, place-lid-closed, place-lid-open, stack-place-lid-closed, stack-place-lid-open;
    /// the horizon family horizon-1 to horizon-6, or `horizon` for all six; the relational
    /// family every-colour, not-shape, every-colour-held-out, not-shape-held-out, or
    /// `relational` for all four). Without it, the suite's ten.
    #[arg(long)]
    variant: Option<String>,
    /// Table background: wood or mat (drawn from the seed if not given).
    #[arg(long)]
    background: Option<String>,
    /// The object to move, e.g. "red cube".
    #[arg(long)]
    object: Option<String>,
    /// The object to stack on, e.g. "blue brick".
    #[arg(long)]
    target: Option<String>,
    /// Number of distractor objects (0-3).
    #[arg(long)]
    distractors: Option<usize>,
    /// Liquid drops in the pour tasks (30-120).
    #[arg(long, default_value_t = 32)]
    drops: usize,
}

#[derive(Args)]
struct ExpertArgs {
    #[command(flatten)]
    task: TaskArgs,
    /// Episodes per variant.
    #[arg(long, default_value_t = 100)]
    episodes: u64,
    /// First seed; episode i uses seed + i.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Print one JSON document instead of the table.
    #[arg(long)]
    json: bool,
}

#[derive(Args)]
struct RenderArgs {
    #[command(flatten)]
    task: TaskArgs,
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Output folder.
    #[arg(long, default_value = "out/render")]
    out: PathBuf,
    /// Print one JSON document (paths and episode summary).
    #[arg(long)]
    json: bool,
}

#[derive(Args)]
struct BenchArgs {
    /// Expert episodes to time (over the variants in turn).
    #[arg(long, default_value_t = 20)]
    episodes: u64,
    /// Expert pour episodes to time on the fullest scene.
    #[arg(long, default_value_t = 5)]
    pour_episodes: u64,
    /// Repetitions; medians are reported.
    #[arg(long, default_value_t = 3)]
    repeats: usize,
    #[arg(long)]
    json: bool,
}

/// mimalloc in place of the system allocator. A training step allocates and frees thousands of
/// tensors; glibc's malloc returned the larger ones to the kernel, which faulted their pages in
/// and zeroed them again on the next step. 150-step narrow runs were 5-15% faster with it
/// (docs/results/bench.md). Numerics are unchanged: the runs' losses are identical.
#[global_allocator]
static GLOBAL: mimalloc::MiMalloc = mimalloc::MiMalloc;

fn main() -> ExitCode {
    // Rust ignores SIGPIPE, so printing into a closed pipe (`istar ... | head`) would panic;
    // with the default action the process ends quietly, as command-line tools do.
    #[cfg(unix)]
    // SAFETY: called first in main, before any thread is started or output written.
    unsafe {
        libc::signal(libc::SIGPIPE, libc::SIG_DFL);
    }
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Sim(SimCommand::Expert(a)) => sim_cmd::expert(a),
        Command::Sim(SimCommand::Render(a)) => sim_cmd::render(a),
        Command::Sim(SimCommand::Bench(a)) => sim_cmd::bench(a),
        Command::Model(ModelCommand::Info { json }) => model_cmd::info(json),
        Command::Model(ModelCommand::Convert { weights, out, to }) => model_cmd::convert(&weights, &out, &to),
        Command::Train(a) => train_cmd::train(a),
        Command::Eval(a) => train_cmd::evaluate(a),
        Command::Trace(a) => train_cmd::trace(a),
        Command::Bench(a) => bench_cmd::bench(a),
        Command::Demo(a) => demo_cmd::demo(a),
        Command::Ur3(c) => ur3_cmd::run(c),
        Command::Vima(c) => vima_cmd::run(c),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e}");
            ExitCode::from(2)
        }
    }
}

impl TaskArgs {
    /// The variants selected (all when none is named).
    fn variants(&self) -> Result<Vec<Variant>, String> {
        match &self.variant {
            Some(v) if v == "horizon" => Ok(Variant::HORIZON.to_vec()),
            Some(v) if v == "relational" => Ok(Variant::RELATIONAL.to_vec()),
            Some(v) => Ok(vec![v.parse::<Variant>().map_err(|e| e.to_string())?]),
            None => Ok(Variant::ALL.to_vec()),
        }
    }

    fn spec(&self, variant: Variant, seed: u64) -> Result<TaskSpec, String> {
        let mut spec = TaskSpec::new(variant, seed);
        spec.background = match self.background.as_deref() {
            None => None,
            Some("wood") => Some(Background::Wood),
            Some("mat") => Some(Background::Mat),
            Some(other) => return Err(format!("unknown background '{other}' (known: wood, mat)")),
        };
        spec.object = self.object.as_deref().map(str::parse::<ObjectName>).transpose().map_err(|e| e.to_string())?;
        spec.target = self.target.as_deref().map(str::parse::<ObjectName>).transpose().map_err(|e| e.to_string())?;
        spec.distractors = self.distractors;
        spec.drops = self.drops;
        Ok(spec)
    }
}

/// Runs the expert once.
fn expert_episode(spec: &TaskSpec, on_chunk: &mut dyn FnMut(&World, Option<&Decision>)) -> Result<Episode, String> {
    let mut policy = ExpertPolicy::new();
    run_episode(spec, &mut policy, &EpisodeConfig::for_variant(spec.variant), on_chunk).map_err(|e| e.to_string())
}
