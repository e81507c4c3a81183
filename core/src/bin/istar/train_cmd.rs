//! `istar train` and `istar eval`: behaviour cloning on the expert's demonstrations with the
//! paper's subtask supervision, and closed-loop evaluation with a report.
use clap::Args;
use indicatif::{ProgressBar, ProgressStyle};
use istar_core::data::demos::{self, DemoConfig, Labeller, NoisyLabeller, PredicateLabeller};
use istar_core::data::features::ModelSize;
use istar_core::model::{weights, Method};
use istar_core::sim::observation::Perception;
use istar_core::sim::tasks::Variant;
use istar_core::train::eval::{self, EpisodeResult, EvalConfig};
use istar_core::train::{dagger, Layout, TrainBackend, TrainConfig, TrainSummary, Trainer};
use serde_json::json;
use std::path::{Path, PathBuf};
use std::time::Instant;

#[derive(Args)]
pub struct TrainArgs {
    /// Methods to train, one after the other on the same demonstrations (istar, goal, subs,
    /// stacked, no-graph, no-align, no-entropy).
    #[arg(long, value_delimiter = ',', default_value = "istar")]
    method: Vec<String>,
    /// Model size: small, large, narrow (small at d_model 128), or tiny (for quick runs).
    #[arg(long, default_value = "small")]
    size: String,
    /// How the methods with a subprompt projector are built: "shared" (the lower half of the
    /// policy's backbone is the concept encoder, and the graph and projector run in a prompt
    /// space of half its width; the shipped layout), "shared-wide" (the same trunk at the
    /// backbone's width) or "separate" (two whole instances). Goal, subs and stacked are
    /// built one way.
    #[arg(long, default_value = "shared")]
    layout: String,
    /// Training seed (initialisation and episode order).
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Optimizer steps per method (14,000: twice the 7,000 of the earlier recipe, chosen on
    /// validation seeds, docs/results/steps.md).
    #[arg(long, default_value_t = 14_000)]
    steps: usize,
    /// Episodes played side by side; each step sees `lanes · bptt` samples.
    #[arg(long, default_value_t = 8)]
    lanes: usize,
    /// Consecutive queries of each lane per step, backpropagated through together (the
    /// concept graph's recurrent state carries its gradient across them); 1 = cut after every
    /// query.
    #[arg(long, default_value_t = 4)]
    bptt: usize,
    /// Scheduled sampling: the share of the run over which the probability that the action
    /// policy reads the true subprompt, instead of the projected one, falls from 1 to 0
    /// (methods with a projector; 0 = off).
    #[arg(long, default_value_t = 0.5)]
    scheduled_sampling: f64,
    /// Weight of the pad target: projected subprompt tokens past the true subprompt are pulled
    /// to zero (the policy reads all of them); 0 leaves them unsupervised.
    #[arg(long, default_value_t = 1.0)]
    w_pad: f64,
    /// Scale of the rotations the chunk head regresses: radians times this (1 = radians, which
    /// keeps a pour's 1–2 rad turns in the head's reach; 10 = deci-radians, the earlier recipe).
    #[arg(long, default_value_t = istar_core::data::features::ROT_SCALE)]
    rot_scale: f32,
    /// Weight of the rotation dimensions in the chunk L1 loss (translations and the gripper
    /// weigh 1); `--rot-scale 1 --w-rot 10` costs a rotation error as `--rot-scale 10` does.
    #[arg(long, default_value_t = 1.0)]
    w_rot: f64,
    /// No memory across queries: iSTAR's graph state (eq. 3's h_{t-1}) and previous action
    /// concept start from zero at every query, so the model reads the current observation and
    /// prompt alone, as `goal` and `subs` do (an ablation of the recurrence).
    #[arg(long)]
    no_memory: bool,
    /// Above iSTAR's shared trunk, the action policy's own layers also read the trunk's states
    /// of the goal prompt (not only its object and proprio states and the subprompt), as the
    /// upper layers of the paper's OpenVLA-OFT integration continue the whole sequence.
    #[arg(long)]
    trunk_goal: bool,
    /// Peak learning rate.
    #[arg(long, default_value_t = 1e-3)]
    lr: f64,
    /// Weight of the structure loss (eq. 7); the authors' release uses 0.1.
    #[arg(long, default_value_t = 0.1)]
    w_structure: f64,
    /// Weight of the subprompt loss; the authors' release uses 0.1.
    #[arg(long, default_value_t = 0.1)]
    w_subprompt: f64,
    /// λ of eq. 7 (order-gate entropy).
    #[arg(long, default_value_t = 0.01)]
    lambda: f64,
    /// L2 weight decay added to every gradient before Adam (0 = none).
    #[arg(long, default_value_t = 0.0)]
    weight_decay: f64,
    /// Demonstrations per variant: one number for every variant (balanced), or "paper" for the
    /// paper's real-world counts (10+10, 30, 10+10, 20+30+30, 30+30), then optionally
    /// `,VARIANT=N` for single variants (e.g. `200,pour-cup-to-cup=400`). Recorded in parallel.
    #[arg(long, default_value = demos::RECIPE_DEMOS)]
    demos: String,
    /// Phase-shifted query sequences per demonstration (1 to 5): sequence k queries every chunk
    /// from 5·k actions in, so the policy sees off-phase states; 1 = the expert's own queries
    /// (the recipe: docs/results/phases.md).
    #[arg(long, default_value_t = demos::RECIPE_PHASES)]
    phases: usize,
    /// Train on these variants only (comma-separated; the suite's ten when not given). The
    /// horizon family (`horizon-1`...) and the relational one (`every-colour,not-shape`; a model
    /// trained on it embeds their words too) are trained only where named.
    #[arg(long, value_delimiter = ',')]
    variants: Vec<String>,
    /// Seed of the first demonstration of each variant.
    #[arg(long, default_value_t = 0)]
    demo_seed: u64,
    /// Drift (metres, standard deviation per chunk) injected into the executed expert chunks.
    #[arg(long, default_value_t = 0.006)]
    demo_noise: f32,
    /// Share of the expert's chunks that drift (chunks that open or close the gripper never do).
    #[arg(long, default_value_t = 1.0)]
    drift_share: f64,
    /// Rotation drift (radians, standard deviation per axis and chunk) injected into the same
    /// chunks while the gripper is open, so that the demonstrations show a turned tool brought
    /// back (0 = none).
    #[arg(long, default_value_t = 0.0)]
    demo_rot_noise: f32,
    /// Translation drift (metres, standard deviation per chunk) of the chunks with the gripper
    /// open, in place of --demo-noise there, so that the approaches show larger misses brought
    /// back while carried objects drift no more than before (0 = --demo-noise everywhere).
    #[arg(long, default_value_t = 0.0)]
    demo_open_noise: f32,
    /// DAgger rounds: after each of these evenly spaced points in the run, the policy plays
    /// fresh training seeds (from 200,000), the expert re-planned from every state it visits
    /// labels it, and training goes on with those samples added (0 = demonstrations only).
    #[arg(long, default_value_t = 2)]
    dagger: usize,
    /// Episodes per variant the policy plays in each DAgger round: one number for every
    /// variant, then optionally `,VARIANT=N` for single variants (e.g. `30,stack-place-lid-closed=90`).
    #[arg(long, default_value = "30")]
    dagger_episodes: String,
    /// Label noise of the annotator (0 = the predicate labeller as is).
    #[arg(long, default_value_t = 0.0)]
    label_noise: f64,
    /// Annotator samples per segment, majority-voted.
    #[arg(long, default_value_t = 5)]
    votes: usize,
    /// Label every flagged segment (the annotator's votes disagreed) again with the predicate
    /// labeller: the stand-in for the paper's manual refinement (with --label-noise).
    #[arg(long)]
    refine_flagged: bool,
    /// Output folder; each method trains into `<out>/<method>-<size>-s<seed>`.
    #[arg(long, default_value = "runs")]
    out: PathBuf,
    /// Also write each trained model, in `--ship-precision`, as `<ship>/<method>-<size>.istar`
    /// (how the default weights in `weights/` are made).
    #[arg(long)]
    ship: Option<PathBuf>,
    /// The precision of `--ship`'s files: f32, f16 or int8-block32 (`istar model convert`).
    #[arg(long, default_value = "f16")]
    ship_precision: String,
    /// Record the demonstrations again instead of reading them from the cache.
    #[arg(long)]
    fresh_demos: bool,
    /// Where recorded demonstrations are kept, named after their configuration (default
    /// `<out>/demos`); experiments in several output folders can share one.
    #[arg(long)]
    demo_cache: Option<PathBuf>,
    /// Continue from the checkpoints in the output folders.
    #[arg(long)]
    resume: bool,
    /// Steps between checkpoints.
    #[arg(long, default_value_t = 500)]
    checkpoint_every: usize,
    /// Where the training step computes: flex (burn's CPU backend, what every reported run
    /// used) or wgpu (a GPU; a build with `--features wgpu`). Either resumes the other's
    /// checkpoints; a seed starts the same weights on every GPU, though not those of the Flex
    /// run of that seed (burn draws parameters lazily, in the order of first use). DAgger's
    /// episodes and the demonstrations run on the CPU.
    #[arg(long, default_value = "flex")]
    backend: String,
    /// Print one JSON document instead of the progress bar and table.
    #[arg(long)]
    json: bool,
}

fn parse_method(s: &str) -> Result<Method, String> {
    Method::ALL
        .iter()
        .copied()
        .find(|m| m.name() == s)
        .ok_or_else(|| format!("unknown method '{s}' (known: istar, goal, subs, stacked, no-graph, no-align, no-entropy)"))
}

fn parse_size(s: &str) -> Result<ModelSize, String> {
    s.parse()
}

fn size_name(s: ModelSize) -> &'static str {
    s.name()
}

fn bar(len: u64, quiet: bool, what: &str) -> ProgressBar {
    if quiet {
        return ProgressBar::hidden();
    }
    let pb = ProgressBar::new(len);
    pb.set_style(
        ProgressStyle::with_template("{prefix:>12} [{bar:30}] {pos}/{len} {msg} ({elapsed}, eta {eta})")
            .expect("valid template")
            .progress_chars("=> "),
    );
    pb.set_prefix(what.to_string());
    pb
}

/// The version of the recorded demonstrations: bump it when the expert, the simulator or
/// what a [`demos::Demo`] holds changes, so that cached demonstrations are recorded again.
const DEMO_FORMAT: u32 = 4;

/// Demonstrations kept on disk with the configuration that recorded them.
#[derive(serde::Serialize, serde::Deserialize)]
struct CachedDemos {
    format: u32,
    config: serde_json::Value,
    demos: Vec<demos::Demo>,
    failed: usize,
}

/// A file name for a demonstration configuration (FNV-1a of its JSON and the format).
fn demo_cache_key(cfg: &DemoConfig) -> String {
    let json = serde_json::to_string(cfg).expect("serialises");
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for b in json.bytes().chain(DEMO_FORMAT.to_le_bytes()) {
        h ^= b as u64;
        h = h.wrapping_mul(0x0100_0000_01b3);
    }
    format!("demos-{h:016x}")
}

/// The run folder of a method.
pub fn run_dir(out: &Path, method: Method, size: ModelSize, seed: u64) -> PathBuf {
    out.join(format!("{}-{}-s{}", method.name(), size_name(size), seed))
}

pub fn train(a: TrainArgs) -> Result<(), String> {
    let methods: Vec<Method> = a.method.iter().map(|m| parse_method(m)).collect::<Result<_, _>>()?;
    let size = parse_size(&a.size)?;
    let layout: Layout = a.layout.parse()?;
    let backend: TrainBackend = a.backend.parse()?;
    // Before the demonstrations: a machine without the backend learns it now.
    backend.device().map_err(|e| e.to_string())?;
    if !(0.0..=1.0).contains(&a.label_noise) {
        return Err(format!("--label-noise must be in [0, 1], got {}", a.label_noise));
    }
    if !(a.demo_noise >= 0.0 && a.demo_noise < 0.05) {
        return Err(format!("--demo-noise must be in [0, 0.05) metres, got {}", a.demo_noise));
    }
    if !(1..=demos::PHASES).contains(&a.phases) {
        return Err(format!("--phases must be between 1 and {}, got {}", demos::PHASES, a.phases));
    }
    if !(0.0..=1.0).contains(&a.drift_share) {
        return Err(format!("--drift-share must be in [0, 1], got {}", a.drift_share));
    }
    if !(a.demo_rot_noise >= 0.0 && a.demo_rot_noise <= 0.3) {
        return Err(format!("--demo-rot-noise must be in [0, 0.3] radians, got {}", a.demo_rot_noise));
    }
    if !(a.demo_open_noise >= 0.0 && a.demo_open_noise < 0.05) {
        return Err(format!("--demo-open-noise must be in [0, 0.05) metres, got {}", a.demo_open_noise));
    }
    let counts = demos::counts_from_spec(&a.demos)?;
    let most = counts.iter().map(|(_, n)| *n as u64).max().unwrap_or(0);
    if a.demo_seed.saturating_add(most) > dagger::DAGGER_SEED_BASE {
        return Err(format!(
            "demonstration seeds {}..{} would reach DAgger's (from {}); training seeds stay below the validation seeds (from 500,000)",
            a.demo_seed,
            a.demo_seed.saturating_add(most),
            dagger::DAGGER_SEED_BASE
        ));
    }
    if a.dagger > 30 {
        return Err("--dagger must be at most 30 rounds".into());
    }
    let counts: Vec<(Variant, usize)> = if a.variants.is_empty() {
        // The suite's ten: the horizon family is trained only where it is named.
        counts.into_iter().filter(|(v, _)| Variant::ALL.contains(v)).collect()
    } else {
        let keep: Vec<Variant> = a.variants.iter().map(|v| v.parse::<Variant>().map_err(|e| e.to_string())).collect::<Result<_, _>>()?;
        if let Some(v) = keep.iter().find(|v| v.held_out()) {
            return Err(format!(
                "--variants {v}: the held-out variants are for evaluation only (train on {}, whose scenes never show their pairs)",
                v.name().trim_end_matches("-held-out")
            ));
        }
        counts.into_iter().filter(|(v, _)| keep.contains(v)).collect()
    };
    let trained: Vec<Variant> = counts.iter().filter(|(_, n)| *n > 0).map(|(v, _)| *v).collect();
    let dagger_counts = dagger::episodes_from_spec(&a.dagger_episodes, &trained)?;
    if a.dagger > 0 && dagger_counts.iter().all(|(_, n)| *n == 0) {
        return Err("--dagger-episodes must be at least 1 when --dagger is set".into());
    }
    // Check every configuration before the long part.
    let configs: Vec<TrainConfig> = methods
        .iter()
        .map(|m| {
            let mut c = TrainConfig::with_layout(*m, size, a.seed, layout);
            c.steps = a.steps;
            c.lanes = a.lanes;
            c.bptt = a.bptt;
            c.scheduled_sampling = a.scheduled_sampling;
            c.w_pad = a.w_pad;
            c.rot_scale = a.rot_scale;
            c.w_rot = a.w_rot;
            c.memory = !a.no_memory;
            c.trunk_goal = a.trunk_goal;
            c.relational_words = trained.iter().any(|v| v.relational());
            c.lr = a.lr;
            c.w_structure = a.w_structure;
            c.w_subprompt = a.w_subprompt;
            c.lambda_entropy = a.lambda;
            c.weight_decay = a.weight_decay;
            c.checkpoint_every = a.checkpoint_every;
            c.validate().map_err(|e| e.to_string()).map(|_| c)
        })
        .collect::<Result<_, _>>()?;
    std::fs::create_dir_all(&a.out).map_err(|e| format!("cannot create output folder {}: {e}", a.out.display()))?;
    let ship_precision = weights::Precision::from_name(&a.ship_precision).map_err(|e| format!("--ship-precision: {e}"))?;
    if let Some(ship) = &a.ship {
        std::fs::create_dir_all(ship).map_err(|e| format!("cannot create --ship folder {}: {e}", ship.display()))?;
    }
    if a.resume {
        for c in &configs {
            let ck = Trainer::checkpoint_path(&run_dir(&a.out, c.method, size, a.seed));
            if !ck.join("progress.json").exists() {
                return Err(format!("--resume: no checkpoint at {}", ck.display()));
            }
        }
    }

    let t0 = Instant::now();
    let dcfg = DemoConfig {
        counts,
        seed: a.demo_seed,
        noise: a.demo_noise,
        drift_share: a.drift_share,
        rot_noise: a.demo_rot_noise,
        open_noise: a.demo_open_noise,
    };
    let total: usize = dcfg.counts.iter().map(|c| c.1).sum();
    // Every method and seed of an experiment trains on the same demonstrations: they are
    // recorded once and kept in `<out>/demos/`, named after their configuration.
    let cache = a.demo_cache.clone().unwrap_or_else(|| a.out.join("demos")).join(format!("{}.json", demo_cache_key(&dcfg)));
    let cached: Option<CachedDemos> = if a.fresh_demos {
        None
    } else {
        std::fs::read(&cache)
            .ok()
            .and_then(|b| serde_json::from_slice::<CachedDemos>(&b).ok())
            .filter(|c| c.format == DEMO_FORMAT && dcfg.matches(&c.config))
    };
    let from_cache = cached.is_some();
    let (demos, failed) = match cached {
        Some(c) => (c.demos, c.failed),
        None => {
            let pb = bar(total as u64, a.json, "demos");
            let (demos, failed) = demos::collect(&dcfg, &|_, _| pb.inc(1)).map_err(|e| e.to_string())?;
            pb.finish_and_clear();
            let doc = CachedDemos { format: DEMO_FORMAT, config: serde_json::to_value(&dcfg).expect("serialises"), demos, failed };
            if let Some(dir) = cache.parent() {
                std::fs::create_dir_all(dir).map_err(|e| format!("cannot create {}: {e}", dir.display()))?;
            }
            istar_core::train::write_atomic(&cache, &serde_json::to_vec(&doc).expect("serialises")).map_err(|e| e.to_string())?;
            (doc.demos, doc.failed)
        }
    };
    let demo_s = t0.elapsed().as_secs_f64();
    let mut base = PredicateLabeller;
    let mut noisy = NoisyLabeller::new(PredicateLabeller, a.label_noise, a.seed ^ 0x1abe1);
    let labeller: &mut dyn Labeller = if a.label_noise > 0.0 { &mut noisy } else { &mut base };
    let votes = if a.label_noise > 0.0 { a.votes } else { 1 };
    let mut data = demos::label_refined(&demos, labeller, votes, a.phases, a.refine_flagged).map_err(|e| e.to_string())?;
    data.report.failed_demos = failed;
    let refined = if a.refine_flagged { "-refined" } else { "" };
    let label_path = a.out.join(format!("labels-noise{}{refined}-s{}.json", a.label_noise, a.seed));
    std::fs::write(&label_path, serde_json::to_vec_pretty(&data.report).expect("serialises"))
        .map_err(|e| format!("cannot write {}: {e}", label_path.display()))?;
    let baseline = demos::no_motion_l1(&data, a.rot_scale, a.w_rot);
    if !a.json {
        eprintln!(
            "{} demonstrations ({} expert failures left out), {} queries, {} segments, labels {:.1}% right, {} segments flagged ({} of them wrong) in {:.0} s; a policy that never moves has action L1 {:.4}",
            data.report.episodes, failed, data.report.queries, data.report.segments,
            100.0 * data.report.query_accuracy, data.report.flagged_segments, data.report.flagged_wrong, demo_s, baseline
        );
    }

    let mut summaries: Vec<(TrainSummary, f64, Vec<dagger::RoundSummary>)> = Vec::new();
    for c in configs {
        let dir = run_dir(&a.out, c.method, size, a.seed);
        let pb = bar(c.steps as u64, a.json, c.method.name());
        let t = Instant::now();
        // Training to each DAgger round, the round's rollouts (kept in the run folder, so a
        // resumed run reads them back instead of playing again), then on with them added.
        let mut run_data = data.clone();
        let mut rounds = Vec::new();
        let stops = dagger::round_steps(c.steps, a.dagger);
        let mut summary = None;
        for r in 0..=stops.len() {
            let until = stops.get(r).copied().unwrap_or(c.steps);
            let resume = a.resume || r > 0;
            // A resumed run past this round's training goes straight on to its rollouts (its
            // checkpoint was written with the rounds' samples added).
            let past = resume && r < stops.len() && Trainer::checkpoint_step(&dir).is_some_and(|s| s >= until);
            let trainer = Trainer::new(c.clone(), &run_data, &dir).map_err(|e| e.to_string())?.with_backend(backend);
            if !past {
                summary = Some(
                    trainer
                        .run_until(resume, Some(until), &mut |rec| {
                            pb.set_position(rec.step as u64);
                            pb.set_message(format!("L1 {:.3}", rec.action));
                        })
                        .map_err(|e| e.to_string())?,
                );
            }
            if r == stops.len() {
                break;
            }
            let file = dir.join(format!("dagger-round{}.json", r + 1));
            if past && !file.exists() && Trainer::checkpoint_step(&dir) != Some(until) {
                return Err(format!("{}: the run is past DAgger round {} but its rollouts are missing", file.display(), r + 1));
            }
            let t_round = Instant::now();
            let rollouts: Vec<dagger::Rollout> = match std::fs::read(&file) {
                Ok(bytes) => serde_json::from_slice(&bytes).map_err(|e| format!("{}: {e}", file.display()))?,
                Err(_) => {
                    pb.set_message(format!("DAgger round {}", r + 1));
                    let ckpt = Trainer::checkpoint_path(&dir).join("model.istar");
                    let bytes = std::fs::read(&ckpt).map_err(|e| format!("cannot read {}: {e}", ckpt.display()))?;
                    let rolled = dagger::rollouts(&bytes, &dagger_counts, r, 8)?;
                    istar_core::train::write_atomic(&file, &serde_json::to_vec(&rolled).expect("serialises")).map_err(|e| e.to_string())?;
                    rolled
                }
            };
            dagger::append(&mut run_data, &rollouts).map_err(|e| e.to_string())?;
            rounds.push(dagger::RoundSummary::of(r + 1, until, &rollouts, t_round.elapsed().as_secs_f64()));
        }
        let summary = summary.expect("at least one training stage");
        pb.finish_and_clear();
        if let Some(ship) = &a.ship {
            let to = ship.join(format!("{}-{}.istar", c.method.name(), size_name(size)));
            let model = weights::load(Path::new(&summary.weights), &burn::tensor::Device::flex(), None).map_err(|e| e.to_string())?;
            weights::save_as(&model, &to, ship_precision).map_err(|e| e.to_string())?;
        }
        summaries.push((summary, t.elapsed().as_secs_f64(), rounds));
    }
    let total_s = t0.elapsed().as_secs_f64();
    if a.json {
        let runs: Vec<_> = summaries.iter().map(|(s, wall, rounds)| json!({ "summary": s, "wall_s": wall, "dagger": rounds })).collect();
        println!(
            "{}",
            json!({
                "command": "train", "demos": data.report, "demo_seconds": demo_s, "demos_from_cache": from_cache, "no_motion_l1": baseline, "backend": backend.name(), "runs": runs, "total_seconds": total_s
            })
        );
    } else {
        println!(
            "{:<11} {:>7} {:>10} {:>10} {:>10} {:>9} {:>9}  weights",
            "method", "steps", "L1", "structure", "subprompt", "params", "time (s)"
        );
        for (s, wall, _) in &summaries {
            let r = s.final_record.as_ref();
            let f = |v: Option<f64>| v.map(|x| format!("{x:.4}")).unwrap_or_else(|| "-".into());
            println!(
                "{:<11} {:>7} {:>10} {:>10} {:>10} {:>9} {:>9.0}  {}",
                s.config.method.name(),
                s.steps,
                f(r.map(|r| r.action)),
                f(r.and_then(|r| r.structure)),
                f(r.and_then(|r| r.subprompt)),
                s.params,
                wall,
                s.weights
            );
        }
        println!("total {total_s:.0} s (demonstrations {demo_s:.0} s)");
    }
    Ok(())
}

#[derive(Args)]
pub struct EvalArgs {
    /// Weight files to evaluate; files of the same method are its training seeds. `NAME=FILE`
    /// puts a file in a row of its own name (files of one name are that row's seeds), e.g. the
    /// rows of a training ablation of one method.
    #[arg(long, num_args = 1.., required_unless_present = "recorded")]
    weights: Vec<String>,
    /// Evaluations recorded before (the JSON that `--report` writes), joined to this report as
    /// they are, without playing their episodes again: a row's seeds may come from runs that no
    /// longer exist on this machine, and test seeds are played once per model. Their settings
    /// (variants, episodes, seeds, horizon, execution, prompt, quantisation) must be this
    /// command's.
    #[arg(long, num_args = 1..)]
    recorded: Vec<PathBuf>,
    /// Episodes per variant and weight file.
    #[arg(long, default_value_t = 50)]
    episodes: usize,
    /// Variants (comma-separated; all when not given).
    #[arg(long, value_delimiter = ',')]
    variant: Vec<String>,
    /// First evaluation seed (demonstrations use seeds from 0).
    #[arg(long, default_value_t = eval::EVAL_SEED_BASE)]
    seed: u64,
    /// Worker threads (default: all cores).
    #[arg(long)]
    threads: Option<usize>,
    /// Actions of each predicted chunk executed before the policy is queried again (1 to 25;
    /// 25 = the whole chunk). The episode's time limit stays the same.
    #[arg(long, default_value_t = istar_core::robot::chunk::CHUNK_LEN)]
    execute: usize,
    /// A diagnostic: methods with a subprompt projector act on the true subprompt of the
    /// subtask the scene needs next (from the predicates) instead of their projected one, so
    /// their action policy is measured apart from their pre-action module.
    #[arg(long)]
    oracle_subprompt: bool,
    /// Play this typed goal instead of each variant's own prompt, to measure what a paraphrase
    /// does to success: "place {object} in the box". {object} (the object moved; the source
    /// cup of a pour), {target} (what it goes on or into), {container} and {lid} are filled
    /// from each scene; a literal prompt ("put the red cube into the container") suits one seed.
    #[arg(long)]
    prompt: Option<String>,
    /// Observations as a camera-based detector gives them instead of exact poses: `camera`
    /// (5 mm of position jitter, a spurious object in one observation of ten, the lid seen only
    /// as closed, ajar or open and wrong one time in ten; the same errors for every model on
    /// the same scene), or `JITTER,SPURIOUS,LID` for other amounts (metres, probabilities).
    #[arg(long)]
    perception: Option<String>,
    /// Play every model with its parameters rounded to 8-bit integers and back, with one
    /// scale per tensor (`int8`) or per block of 32 consecutive elements (`int8-block32`), to
    /// measure what such weights would cost in success before any are shipped; the report's
    /// JSON records it (`quantize`).
    #[arg(long, value_parser = ["int8", "int8-block32"])]
    quantize: Option<String>,
    /// Write the report as `<report>.md` and `<report>.json`.
    #[arg(long)]
    report: Option<PathBuf>,
    /// The command line to quote in the report (default: this one).
    #[arg(long)]
    command: Option<String>,
    /// A markdown file whose text goes into the report (setup, timings, observations).
    #[arg(long)]
    notes: Option<PathBuf>,
    #[arg(long)]
    json: bool,
}

/// A report row: its label, method, weight files and their episodes per variant.
type Row = (String, Method, Vec<String>, Vec<Vec<EpisodeResult>>);

/// Adds one weight file's episodes to its row (a new row for a new label). A file twice in one
/// row would count one model as two training seeds.
fn add_run(rows: &mut Vec<Row>, name: String, method: Method, file: String, results: Vec<EpisodeResult>) -> Result<(), String> {
    match rows.iter_mut().find(|r| r.0 == name) {
        Some(r) if r.1 != method => {
            Err(format!("row '{name}' mixes methods ({} and {}): give the files other names", r.1.name(), method.name()))
        }
        Some(r) if r.2.contains(&file) => Err(format!("row '{name}' has {file} twice: one model would count as two training seeds")),
        Some(r) => {
            r.2.push(file);
            r.3.push(results);
            Ok(())
        }
        None => {
            rows.push((name, method, vec![file], vec![results]));
            Ok(())
        }
    }
}

/// One run of a recorded evaluation: its row's label, method, weight file and episodes.
type RecordedRun = (String, Method, String, Vec<EpisodeResult>);

/// The runs of an evaluation recorded by `--report`, refused unless it was played with this
/// evaluation's settings.
fn read_recorded(path: &Path, cfg: &EvalConfig, quantize: Option<&str>) -> Result<Vec<RecordedRun>, String> {
    #[derive(serde::Deserialize)]
    struct Doc {
        config: EvalConfig,
        #[serde(default)]
        quantize: Option<String>,
        weights: Vec<Files>,
        episodes: Vec<Runs>,
    }
    #[derive(serde::Deserialize)]
    struct Files {
        label: String,
        files: Vec<String>,
    }
    #[derive(serde::Deserialize)]
    struct Runs {
        label: String,
        method: String,
        runs: Vec<Vec<EpisodeResult>>,
    }
    let at = |e: String| format!("recorded evaluation {}: {e}", path.display());
    let bytes = std::fs::read(path).map_err(|e| at(format!("cannot read it: {e}")))?;
    let doc: Doc = serde_json::from_slice(&bytes).map_err(|e| at(format!("not an `istar eval --report` JSON: {e}")))?;
    let c = &doc.config;
    let same = [
        ("variants", c.variants == cfg.variants),
        ("episodes", c.episodes == cfg.episodes),
        ("first seed", c.seed_base == cfg.seed_base),
        ("horizon", c.extra_chunks == cfg.extra_chunks),
        ("execute", c.execute == cfg.execute),
        ("oracle subprompt", c.oracle_subprompt == cfg.oracle_subprompt),
        ("prompt", c.prompt == cfg.prompt),
        ("perception", c.perception == cfg.perception),
        ("quantize", doc.quantize.as_deref() == quantize),
        // Any other setting, including one added after this list: all but the worker threads.
        ("a setting", EvalConfig { threads: cfg.threads, ..c.clone() } == *cfg),
    ];
    if let Some((what, _)) = same.iter().find(|(_, ok)| !ok) {
        return Err(at(format!("it was played with other settings ({what} differs) than this evaluation's")));
    }
    let mut out = Vec::new();
    for r in doc.episodes {
        let method = parse_method(&r.method).map_err(at)?;
        let files = doc.weights.iter().find(|w| w.label == r.label).map(|w| w.files.clone()).unwrap_or_default();
        if files.len() != r.runs.len() {
            return Err(at(format!("row '{}' has {} runs but {} weight files", r.label, r.runs.len(), files.len())));
        }
        for (file, results) in files.into_iter().zip(r.runs) {
            if results.len() != cfg.variants.len() * cfg.episodes {
                return Err(at(format!("{file} has {} episodes, not {}", results.len(), cfg.variants.len() * cfg.episodes)));
            }
            out.push((r.label.clone(), method, file, results));
        }
    }
    Ok(out)
}

/// `NAME=FILE` as a row name and a file; a plain path (even one with `=` in a folder's name)
/// has no name.
fn split_label(arg: &str) -> (Option<String>, PathBuf) {
    match arg.split_once('=') {
        Some((name, file)) if !name.is_empty() && !name.contains('/') && !file.is_empty() => (Some(name.to_string()), PathBuf::from(file)),
        _ => (None, PathBuf::from(arg)),
    }
}

#[derive(Args)]
pub struct TraceArgs {
    /// The weight file.
    #[arg(long)]
    weights: PathBuf,
    /// The task variant.
    #[arg(long)]
    variant: String,
    /// The episode's seed (validation seeds start at 500,000).
    #[arg(long, default_value_t = eval::VALIDATION_SEED_BASE)]
    seed: u64,
    /// Actions of each chunk executed before the next query (1 to 25).
    #[arg(long, default_value_t = istar_core::robot::chunk::CHUNK_LEN)]
    execute: usize,
    /// Print one JSON document instead of the table.
    #[arg(long)]
    json: bool,
}

/// `istar trace`: one episode of a policy beside the expert re-planned at every query.
pub fn trace(a: TraceArgs) -> Result<(), String> {
    use istar_core::train::trace::{trace_episode, Motion};
    let variant: Variant = a.variant.parse().map_err(|e: istar_core::sim::tasks::TaskError| e.to_string())?;
    let bytes = std::fs::read(&a.weights).map_err(|e| format!("cannot read weights {}: {e}", a.weights.display()))?;
    let device = burn::tensor::Device::flex();
    let mut policy = istar_core::agent::ModelPolicy::from_bytes(&bytes, &device).map_err(|e| format!("{}: {e}", a.weights.display()))?;
    let spec = istar_core::sim::tasks::TaskSpec::new(variant, a.seed);
    let (cfg, _) = eval::episode_config(&spec, EvalConfig::default().extra_chunks, a.execute)?;
    let t = trace_episode(&mut policy, &spec, &cfg)?;
    if a.json {
        println!("{}", serde_json::to_string_pretty(&t).map_err(|e| e.to_string())?);
        return Ok(());
    }
    println!("{} seed {} ({}): \"{}\"", variant, a.seed, eval::seed_range(a.seed), t.prompt);
    println!("translation in cm, rotation in rad (base frame), gripper of the last action; expert re-planned from each state");
    let m = |m: &Motion| {
        let [x, y, z] = m.translation.map(|v| v * 100.0);
        let [rx, ry, rz] = m.rotation;
        format!("{x:+5.1} {y:+5.1} {z:+5.1} | {rx:+5.2} {ry:+5.2} {rz:+5.2} | {:.0}", m.gripper)
    };
    for r in &t.rows {
        let policy = r.policy.as_ref().map(m).unwrap_or_else(|| format!("error: {}", r.error.as_deref().unwrap_or("?")));
        println!(
            "q{:<3} tcp {:5.1} {:5.1} {:5.1} cm, tilt {:4.2}, holds {:<16} needs \"{}\"{}",
            r.query,
            r.tcp[0] * 100.0,
            r.tcp[1] * 100.0,
            r.tcp[2] * 100.0,
            r.tool_tilt,
            r.held.as_deref().unwrap_or("nothing"),
            r.needed,
            r.read_back.as_ref().map(|s| format!(", reads back \"{s}\"")).unwrap_or_default()
        );
        println!("      policy {policy}");
        println!("      expert {}", m(&r.expert));
    }
    match &t.error {
        Some(e) => println!("ended by a policy error: {e}"),
        None => println!("ended: {}", serde_json::to_string(&t.ended).map_err(|e| e.to_string())?.trim_matches('"')),
    }
    println!("success: {}, staged score {:?}", t.success, t.score.stages);
    Ok(())
}

/// `--perception`: `camera`, or `JITTER,SPURIOUS,LID`.
fn parse_perception(s: &str) -> Result<Perception, String> {
    let p = if s == "camera" {
        Perception::CAMERA
    } else {
        let v: Vec<f32> =
            s.split(',').map(|x| x.trim().parse::<f32>()).collect::<Result<_, _>>().map_err(|e| format!("--perception {s}: {e}"))?;
        let [jitter, spurious, lid_confusion] =
            <[f32; 3]>::try_from(v).map_err(|_| format!("--perception takes `camera` or three numbers JITTER,SPURIOUS,LID, not '{s}'"))?;
        Perception { jitter, spurious, lid_confusion }
    };
    p.check().map_err(|e| format!("--perception {s}: {e}"))?;
    Ok(p)
}

pub fn evaluate(a: EvalArgs) -> Result<(), String> {
    let mut cfg = EvalConfig {
        episodes: a.episodes,
        seed_base: a.seed,
        execute: a.execute,
        oracle_subprompt: a.oracle_subprompt,
        prompt: a.prompt.clone(),
        perception: a.perception.as_deref().map(parse_perception).transpose()?,
        ..EvalConfig::default()
    };
    if a.episodes == 0 {
        return Err("--episodes must be at least 1".into());
    }
    istar_core::sim::episode::EpisodeConfig { execute: a.execute, ..Default::default() }.check()?;
    if !a.variant.is_empty() {
        cfg.variants = a.variant.iter().map(|v| v.parse::<Variant>().map_err(|e| e.to_string())).collect::<Result<_, _>>()?;
    }
    if let Some(t) = a.threads {
        cfg.threads = t.max(1);
    }
    // Read and check every file first.
    let mut files: Vec<(PathBuf, Vec<u8>, Method, Option<String>)> = Vec::new();
    for w in &a.weights {
        let (label, p) = split_label(w);
        let mut bytes = std::fs::read(&p).map_err(|e| format!("cannot read weights {}: {e}", p.display()))?;
        let c = weights::read_config(&bytes).map_err(|e| format!("{}: {e}", p.display()))?;
        if let Some(q) = &a.quantize {
            let device = burn::tensor::Device::flex();
            let model = weights::from_bytes(&bytes, &device, None).map_err(|e| format!("{}: {e}", p.display()))?;
            let model = match q.as_str() {
                "int8-block32" => weights::fake_quantize_int8_blocks(&model, weights::INT8_BLOCK),
                _ => weights::fake_quantize_int8(&model),
            };
            bytes = weights::to_bytes(&model).map_err(|e| format!("{}: {e}", p.display()))?;
        }
        files.push((p, bytes, c.method, label));
    }
    let notes = match &a.notes {
        Some(p) => std::fs::read_to_string(p).map_err(|e| format!("cannot read notes {}: {e}", p.display()))?,
        None => String::new(),
    };
    if let Some(r) = &a.report {
        if let Some(parent) = r.parent().filter(|p| !p.as_os_str().is_empty()) {
            std::fs::create_dir_all(parent).map_err(|e| format!("cannot create {}: {e}", parent.display()))?;
        }
    }
    // Rows: one per label (the method's name where none is given), its files as seeds.
    let mut rows: Vec<Row> = Vec::new();
    for p in &a.recorded {
        for (name, method, file, results) in read_recorded(p, &cfg, a.quantize.as_deref())? {
            add_run(&mut rows, name, method, file, results)?;
        }
    }
    let t0 = Instant::now();
    for (path, bytes, method, label) in &files {
        let name = label.clone().unwrap_or_else(|| method.name().to_string());
        if let Some(row) = rows.iter().find(|r| r.0 == name) {
            if row.1 != *method {
                return Err(format!("row '{name}' mixes methods ({} and {}): give the files other names", row.1.name(), method.name()));
            }
        }
        let n = cfg.variants.len() * cfg.episodes;
        let pb = bar(n as u64, a.json, &name);
        let results = eval::evaluate(bytes, &cfg, &|_, _| pb.inc(1)).map_err(|e| format!("{}: {e}", path.display()))?;
        pb.finish_and_clear();
        add_run(&mut rows, name, *method, path.display().to_string(), results)?;
    }
    let seconds = t0.elapsed().as_secs_f64();
    let reports: Vec<_> = rows
        .iter()
        .map(|(name, m, _, runs)| eval::MethodReport {
            label: name.clone(),
            ..eval::report(*m, &(0..runs.len() as u64).collect::<Vec<_>>(), runs)
        })
        .collect();
    let command = a.command.clone().unwrap_or_else(|| std::env::args().collect::<Vec<_>>().join(" "));
    let md = eval::markdown(&reports, &cfg, &command, &notes);
    let doc = json!({
        "command": "eval", "invocation": command, "config": cfg, "seed_range": eval::seed_range(cfg.seed_base), "seconds": seconds,
        "weights": rows.iter().map(|(l, m, f, _)| json!({ "label": l, "method": m.name(), "files": f })).collect::<Vec<_>>(),
        "quantize": a.quantize,
        "reports": reports,
        "episodes": rows.iter().map(|(l, m, _, r)| json!({ "label": l, "method": m.name(), "runs": r })).collect::<Vec<_>>(),
    });
    if let Some(r) = &a.report {
        let md_path = r.with_extension("md");
        let json_path = r.with_extension("json");
        std::fs::write(&md_path, &md).map_err(|e| format!("cannot write {}: {e}", md_path.display()))?;
        std::fs::write(&json_path, serde_json::to_vec_pretty(&doc).expect("serialises"))
            .map_err(|e| format!("cannot write {}: {e}", json_path.display()))?;
    }
    if a.json {
        println!("{doc}");
    } else {
        println!("{md}");
        println!("evaluated in {seconds:.0} s");
    }
    Ok(())
}
