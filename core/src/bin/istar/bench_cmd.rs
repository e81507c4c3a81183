//! `istar bench`: policy latency by component, batched throughput, a training step and the
//! simulator's speed, per method and size; `--describe` prints the full model description.
use clap::Args;
use istar_core::agent::ModelPolicy;
use istar_core::bench::{self, median, Stats};
use istar_core::data::features::ModelSize;
use istar_core::model::describe::describe;
use istar_core::model::{IstarConfig, IstarModel, Method, Stage};
use istar_core::sim::episode::ExpertPolicy;
use istar_core::sim::tasks::Variant;
use istar_core::train::{Layout, TrainBackend, TrainConfig};
use serde_json::{json, Value};
use std::collections::BTreeMap;
use std::path::PathBuf;

#[derive(Args)]
pub struct BenchArgs {
    /// Methods (goal, subs, istar, stacked, no-graph, no-align, no-entropy), comma-separated.
    #[arg(long, value_delimiter = ',', default_value = "goal,subs,istar")]
    methods: Vec<String>,
    /// Layouts of iSTAR and its projector ablations: "shared" (the lower half of the policy's
    /// backbone is the concept encoder, and the graph and projector run in a prompt space of
    /// half its width, as shipped), "shared-wide" (the same trunk, the prompt space at the
    /// backbone's width: shipped before) and "separate" (two whole instances at the backbone's
    /// width, the first layout), comma-separated. Goal, subs and stacked have one layout.
    #[arg(long, value_delimiter = ',', default_value = "shared,shared-wide,separate")]
    layouts: Vec<String>,
    /// Model sizes (small, large, tiny, narrow), comma-separated.
    #[arg(long, value_delimiter = ',', default_value = "small")]
    sizes: Vec<String>,
    /// Timed policy queries per run at batch 1 (and as many traced ones for the components).
    #[arg(long, default_value_t = 200)]
    queries: usize,
    /// Untimed warm-up queries before each measurement.
    #[arg(long, default_value_t = 20)]
    warmup: usize,
    /// Runs of every measurement; the table shows the median over runs.
    #[arg(long, default_value_t = 3)]
    runs: usize,
    /// Batch of the throughput figure.
    #[arg(long, default_value_t = 64)]
    batch: usize,
    /// Timed batched queries per run.
    #[arg(long, default_value_t = 10)]
    batch_reps: usize,
    /// Batch of the training step.
    #[arg(long, default_value_t = 32)]
    train_batch: usize,
    /// Timed training steps per run.
    #[arg(long, default_value_t = 5)]
    train_steps: usize,
    /// Where the training-step figures compute: flex (the CPU backend) or wgpu (a GPU; a build
    /// with `--features wgpu`). The queries and the simulator stay on the CPU.
    #[arg(long, default_value = "flex")]
    backend: String,
    /// Lanes of the recipe's training step (its batch is lanes x bptt samples; the recipe has
    /// 8): how far the batch can grow on a backend.
    #[arg(long)]
    train_lanes: Option<usize>,
    /// Threads of the CPU backend (the latency target is for one core).
    #[arg(long, default_value_t = 1)]
    threads: usize,
    /// Leave out the training step.
    #[arg(long)]
    no_train: bool,
    /// Leave out the simulator and closed-loop figures.
    #[arg(long)]
    no_sim: bool,
    /// Seed of the initialisation; the inputs come from held-out episode 1000000.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Also write the JSON document to this file.
    #[arg(long)]
    out: Option<PathBuf>,
    /// Print the full description of each model of --methods x --sizes (configuration, token
    /// layout, architecture, every parameter tensor) as one JSON document, and time nothing.
    #[arg(long)]
    describe: bool,
    /// Print one JSON document instead of the table.
    #[arg(long)]
    json: bool,
}

/// The held-out episode whose observations are the inputs.
const INPUT_SEED: u64 = 1_000_000;

fn parse_methods(v: &[String]) -> Result<Vec<Method>, String> {
    v.iter()
        .map(|s| {
            Method::ALL.iter().copied().find(|m| m.name() == s.trim()).ok_or_else(|| {
                let known: Vec<&str> = Method::ALL.iter().map(|m| m.name()).collect();
                format!("unknown method '{s}' (known: {})", known.join(", "))
            })
        })
        .collect()
}

/// `--layouts`, in the order of [`Layout::ALL`] (the shipped one first).
fn parse_layouts(v: &[String]) -> Result<Vec<Layout>, String> {
    let mut out = v.iter().map(|s| s.parse::<Layout>()).collect::<Result<Vec<_>, _>>()?;
    out.sort();
    out.dedup();
    Ok(out)
}

/// The models of `method` and `size` in the asked layouts, one per model that differs (`goal`
/// has one whatever the layout).
fn models_of(method: Method, size: ModelSize, seed: u64, layouts: &[Layout]) -> Result<Vec<IstarModel>, String> {
    TrainConfig::layout_configs(method, size, layouts).iter().map(|cfg| bench::init(cfg, seed).map_err(|e| e.to_string())).collect()
}

/// The layout of a model as the rows name it: `None` for the methods built one way.
fn build_of(cfg: &IstarConfig) -> Option<&'static str> {
    cfg.method.has_projector().then(|| Layout::of(cfg).name())
}

/// A row's label in the tables: the method and size, "wide" for the shared trunk at the
/// backbone's width, "2x" for two whole instances.
fn row_label(r: &Value) -> String {
    let tag = match r["build"].as_str() {
        Some("shared-wide") => " wide",
        Some("separate") => " 2x",
        _ => "",
    };
    format!("{} {}{tag}", r["method"].as_str().unwrap_or(""), r["size"].as_str().unwrap_or(""))
}

fn parse_sizes(v: &[String]) -> Result<Vec<ModelSize>, String> {
    v.iter().map(|s| s.trim().parse::<ModelSize>()).collect()
}

/// Medians over runs of each field of per-run [`Stats`].
fn pooled(runs: &[Stats]) -> Value {
    let f = |g: fn(&Stats) -> f64| median(&runs.iter().map(g).collect::<Vec<_>>());
    json!({ "p50_ms": f(|s| s.p50), "p99_ms": f(|s| s.p99), "mean_ms": f(|s| s.mean), "min_ms": f(|s| s.min),
            "runs": runs })
}

pub fn bench(a: BenchArgs) -> Result<(), String> {
    let methods = parse_methods(&a.methods)?;
    let sizes = parse_sizes(&a.sizes)?;
    let layouts = parse_layouts(&a.layouts)?;
    if methods.is_empty() || sizes.is_empty() || layouts.is_empty() {
        return Err("give at least one method, one size and one layout".into());
    }
    if a.describe {
        let mut models = Vec::new();
        for &size in &sizes {
            for &method in &methods {
                for model in models_of(method, size, a.seed, &layouts)? {
                    let mut d = serde_json::to_value(describe(&model)).map_err(|e| e.to_string())?;
                    d["size"] = json!(size.name());
                    d["layout"] = json!(model.cfg.layout());
                    d["build"] = json!(build_of(&model.cfg));
                    models.push(d);
                }
            }
        }
        let doc = json!({ "command": "bench --describe", "models": models });
        return emit(&a, &doc, true);
    }
    if a.runs == 0
        || a.queries == 0
        || a.batch == 0
        || a.batch_reps == 0
        || a.train_batch == 0
        || a.train_steps == 0
        || a.train_lanes == Some(0)
    {
        return Err("--runs, --queries, --batch, --batch-reps, --train-batch, --train-lanes and --train-steps must be at least 1".into());
    }
    let backend: TrainBackend = a.backend.parse()?;
    if !a.no_train {
        backend.device().map_err(|e| e.to_string())?;
    }
    bench::set_threads(a.threads)?;
    let traj = bench::trajectory(Variant::PlaceLidClosed, INPUT_SEED)?;
    let goal_tokens = bench::batch_inputs(&traj, 1)?.inputs[0].prompt.len();
    let data = if a.no_train { None } else { Some(bench::place_dataset(2, 0)?) };
    // Every model of methods x sizes; batch-1 queries take turns across all of them.
    let mut labels = Vec::new();
    let mut policies = Vec::new();
    for &size in &sizes {
        for &method in &methods {
            for model in models_of(method, size, a.seed, &layouts)? {
                labels.push((method, size));
                policies.push(ModelPolicy::new(model));
            }
        }
    }
    let batch_in = bench::batch_inputs(&traj, a.batch)?;
    let k = policies.len();
    let mut query = vec![Vec::new(); k];
    let mut other = vec![Vec::new(); k];
    let mut stages: Vec<BTreeMap<Stage, Vec<f64>>> = vec![BTreeMap::new(); k];
    let (mut trimmed, mut padded) = (vec![Vec::new(); k], vec![Vec::new(); k]);
    let (mut batch_ms, mut train_ms, mut window_ms) = (vec![Vec::new(); k], vec![Vec::new(); k], vec![Vec::new(); k]);
    let mut window_phases: Vec<Vec<bench::StepPhases>> = vec![Vec::new(); k];
    // The recipe's step: `lanes` episodes side by side, `bptt` queries each (`istar train`).
    let mut recipe = TrainConfig::new(Method::Istar, ModelSize::Small, a.seed);
    if let Some(l) = a.train_lanes {
        recipe.lanes = l;
    }
    for _ in 0..a.runs {
        let times = bench::time_queries(&mut policies, &traj, a.warmup, a.queries).map_err(|e| e.to_string())?;
        for (i, t) in times.iter().enumerate() {
            query[i].push(Stats::of(&t.total));
            other[i].push(median(&t.other));
            for (s, v) in &t.stages {
                stages[i].entry(*s).or_default().push(median(v));
            }
        }
        for (i, policy) in policies.iter().enumerate() {
            let (method, size) = labels[i];
            let cfg = &policy.model().cfg;
            let label = format!("{} {} ({})", method.name(), size.name(), cfg.layout());
            // Before/after of one hot-spot fix: the policy backbone over the scene's object
            // tokens (now) and over every slot with the empty ones masked (before), in turns.
            // (A policy above a shared trunk has no whole backbone to time alone.)
            if policy.model().policy.backbone.is_some() {
                let (in_trim, in_pad) =
                    (bench::backbone_input(policy.model(), &traj, 0)?, bench::backbone_input(policy.model(), &traj, usize::MAX)?);
                let (t, p) = bench::time_policy_backbone(policy.model(), &in_trim, &in_pad, a.warmup, a.queries);
                trimmed[i].push(median(&t));
                padded[i].push(median(&p));
            }
            let b = bench::time_batch(policy.model(), &batch_in, 1, a.batch_reps).map_err(|e| format!("{label}: {e}"))?;
            batch_ms[i].push(median(&b));
            if let Some(d) = &data {
                let mut step = bench::TrainStep::new(method, size, a.seed, Layout::of(cfg), d, a.train_batch, 1, backend)?;
                train_ms[i].push(median(&bench::time_train_steps(&mut step, 1, a.train_steps)?));
                let mut window = bench::TrainStep::new(method, size, a.seed, Layout::of(cfg), d, recipe.lanes, recipe.bptt, backend)?;
                let (total, phases) = bench::time_train_phases(&mut window, 1, a.train_steps)?;
                window_ms[i].push(median(&total));
                window_phases[i].push(phases);
            }
        }
    }
    let mut rows = Vec::new();
    for (i, policy) in policies.iter().enumerate() {
        let (method, size) = labels[i];
        let per_batch = median(&batch_ms[i]);
        let components: serde_json::Map<String, Value> =
            stages[i].iter().map(|(s, v)| (s.name().to_string(), json!({ "median_ms": median(v), "runs": v }))).collect();
        rows.push(json!({
            "method": method.name(), "size": size.name(), "layout": policy.model().cfg.layout(),
            "build": build_of(&policy.model().cfg), "prompt_width": policy.model().cfg.prompt_width(),
            "params": policy.model().param_counts().total,
            "query_batch1": pooled(&query[i]),
            "components": components,
            "unaccounted_ms": median(&other[i]),
            "policy_backbone_object_tokens": (!trimmed[i].is_empty()).then(|| json!({
                "scene_objects_ms": median(&trimmed[i]), "all_slots_padded_ms": median(&padded[i]),
                "runs_scene_objects_ms": trimmed[i], "runs_all_slots_padded_ms": padded[i],
            })),
            "batch": { "size": a.batch, "ms_per_batch": per_batch, "queries_per_s": a.batch as f64 * 1e3 / per_batch, "runs_ms": batch_ms[i] },
            "train_step": (!train_ms[i].is_empty()).then(|| json!({ "batch": a.train_batch, "median_ms": median(&train_ms[i]), "runs_ms": train_ms[i] })),
            "train_recipe_step": (!window_ms[i].is_empty()).then(|| {
                let ms = median(&window_ms[i]);
                let samples = recipe.lanes * recipe.bptt;
                json!({
                    "backend": backend.name(), "lanes": recipe.lanes, "bptt": recipe.bptt, "samples": samples,
                    "slices_in_turn": method.has_pre_action() && policy.model().cfg.memory,
                    "median_ms": ms, "steps_per_s": 1e3 / ms, "samples_per_s": samples as f64 * 1e3 / ms,
                    "runs_ms": window_ms[i],
                    "phases_ms": {
                        "forward": median(&window_phases[i].iter().map(|p| p.forward_ms).collect::<Vec<_>>()),
                        "backward": median(&window_phases[i].iter().map(|p| p.backward_ms).collect::<Vec<_>>()),
                        "gradients_and_adam": median(&window_phases[i].iter().map(|p| p.optimizer_ms).collect::<Vec<_>>()),
                    },
                })
            }),
        }));
    }
    // The targets: small iSTAR under 5 ms at batch 1 on one core, at most 1.3x goal.
    let p50 = |m: &str, s: &str, build: Option<&str>| {
        rows.iter()
            .find(|r| r["method"] == m && r["size"] == s && r["build"].as_str() == build)
            .and_then(|r| r["query_batch1"]["p50_ms"].as_f64())
    };
    let mut targets = Vec::new();
    for &size in &sizes {
        for layout in &layouts {
            if let Some(i) = p50("istar", size.name(), Some(layout.name())) {
                let ratio = p50("goal", size.name(), None).map(|g| i / g);
                targets.push(json!({
                    "size": size.name(), "layout": layout.name(), "istar_p50_ms": i, "under_5_ms": i < 5.0,
                    "istar_over_goal": ratio, "ratio_at_most_1_3": ratio.map(|r| r <= 1.3),
                    "one_core": a.threads == 1,
                }));
            }
        }
    }
    // The matrix products of a training step at batch `train_batch`: rows = samples x the goal
    // policy's tokens per sample (prompt, objects, proprio, readout) of these inputs; the
    // layer shapes of the first size's backbone (attention projections d x d, feed-forward d x 4d
    // and 4d x d), in the three forms a step computes.
    let matmul = if a.no_train {
        None
    } else {
        let (d, ff) = {
            let c = TrainConfig::new(Method::Goal, sizes[0], 0).model_config();
            (c.d_model, c.d_ff)
        };
        let rows = a.train_batch * (goal_tokens + traj.observations[0].overhead.len() + 2);
        let mut out = Vec::new();
        for (k, n, what) in [(d, d, "attention projection"), (d, ff, "feed-forward up"), (ff, d, "feed-forward down")] {
            for form in [bench::MatmulForm::Nn, bench::MatmulForm::Tn, bench::MatmulForm::Nt] {
                let runs: Vec<f64> = (0..a.runs).map(|_| bench::matmul_gflops(rows, k, n, form, 20)).collect();
                out.push(json!({ "layer": what, "m": rows, "k": k, "n": n, "form": form, "gflops": median(&runs), "runs_gflops": runs }));
            }
        }
        Some(out)
    };
    let sim = if a.no_sim {
        None
    } else {
        let mut steps = Vec::new();
        let mut eps = Vec::new();
        let mut bodies = 0;
        let mut closed: BTreeMap<String, Vec<f64>> = BTreeMap::new();
        for _ in 0..a.runs {
            let s = bench::sim_speed(2, 10)?;
            steps.push(s.physics_steps_per_s);
            eps.push(s.expert_episodes_per_s);
            bodies = s.rigid_bodies;
            closed.entry("expert".into()).or_default().push(bench::policy_episodes_per_s(&mut ExpertPolicy::new(), INPUT_SEED, 3)?);
            for &method in &methods {
                let size = sizes[0];
                let mut p = ModelPolicy::new(bench::model(method, size, a.seed, Layout::Shared).map_err(|e| e.to_string())?);
                let key = format!("{} {} (untrained, to the horizon)", method.name(), size.name());
                closed.entry(key).or_default().push(bench::policy_episodes_per_s(&mut p, INPUT_SEED, 1)?);
            }
        }
        let closed: serde_json::Map<String, Value> =
            closed.into_iter().map(|(k, v)| (k, json!({ "median": median(&v), "runs": v }))).collect();
        Some(json!({
            "fullest_scene": { "variant": "pour-cup-to-container", "distractors": 2, "rigid_bodies": bodies },
            "physics_steps_per_s": { "median": median(&steps), "runs": steps },
            "expert_episodes_per_s": { "median": median(&eps), "runs": eps },
            "closed_loop_episodes_per_s": closed,
        }))
    };
    let doc = json!({
        "command": "bench", "machine": bench::machine(), "threads": a.threads, "runs": a.runs,
        "queries_per_run": a.queries, "warmup": a.warmup, "seed": a.seed,
        "inputs": format!("observations of the expert's episode on place-lid-closed seed {INPUT_SEED}"),
        "input_tokens": { "goal_prompt": goal_tokens, "objects": traj.observations[0].overhead.len(), "queries_in_episode": traj.observations.len() },
        "models": rows, "targets": targets, "matmul": matmul, "simulator": sim,
    });
    if !a.json {
        print_table(&doc);
    }
    emit(&a, &doc, a.json)
}

/// Prints `doc` when asked to and writes it to `--out`.
fn emit(a: &BenchArgs, doc: &Value, print: bool) -> Result<(), String> {
    let text = serde_json::to_string_pretty(doc).map_err(|e| e.to_string())?;
    if let Some(path) = &a.out {
        if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
            std::fs::create_dir_all(dir).map_err(|e| format!("cannot create {}: {e}", dir.display()))?;
        }
        std::fs::write(path, format!("{text}\n")).map_err(|e| format!("cannot write {}: {e}", path.display()))?;
    }
    if print {
        println!("{text}");
    }
    Ok(())
}

fn print_table(doc: &Value) {
    let f = |v: &Value| v.as_f64().unwrap_or(f64::NAN);
    println!("machine: {}; {} thread(s); median over {} runs", doc["machine"].as_str().unwrap_or(""), doc["threads"], doc["runs"]);
    println!(
        "inputs: {} ({} prompt tokens, {} objects, {} queries)",
        doc["inputs"].as_str().unwrap_or(""),
        doc["input_tokens"]["goal_prompt"],
        doc["input_tokens"]["objects"],
        doc["input_tokens"]["queries_in_episode"]
    );
    println!();
    println!(
        "{:<17} {:>9} {:>9} {:>9} {:>14} {:>13} {:>16}",
        "model", "params", "p50 ms", "p99 ms", "batch q/s", "train step ms", "recipe steps/s"
    );
    let rows = doc["models"].as_array().cloned().unwrap_or_default();
    for r in &rows {
        let train = r["train_step"]["median_ms"].as_f64().map(|v| format!("{v:.1}")).unwrap_or_else(|| "-".into());
        let recipe = r["train_recipe_step"]["steps_per_s"].as_f64().map(|v| format!("{v:.2}")).unwrap_or_else(|| "-".into());
        println!(
            "{:<17} {:>9} {:>9.2} {:>9.2} {:>14.0} {:>13} {:>16}",
            row_label(r),
            r["params"],
            f(&r["query_batch1"]["p50_ms"]),
            f(&r["query_batch1"]["p99_ms"]),
            f(&r["batch"]["queries_per_s"]),
            train,
            recipe
        );
    }
    println!();
    print!("{:<17}", "component (ms)");
    for s in Stage::ALL {
        print!(" {:>9}", s.name());
    }
    println!(" {:>9}", "other");
    for r in &rows {
        print!("{:<17}", row_label(r));
        for s in Stage::ALL {
            match r["components"][s.name()]["median_ms"].as_f64() {
                Some(v) => print!(" {v:>9.3}"),
                None => print!(" {:>9}", "-"),
            }
        }
        println!(" {:>9.3}", f(&r["unaccounted_ms"]));
    }
    println!();
    println!("policy backbone at batch 1 (ms): over the scene's object tokens (now) vs every slot padded (before)");
    for r in rows.iter().filter(|r| !r["policy_backbone_object_tokens"].is_null()) {
        let p = &r["policy_backbone_object_tokens"];
        println!("{:<17} {:>9.3} vs {:>9.3}", row_label(r), f(&p["scene_objects_ms"]), f(&p["all_slots_padded_ms"]));
    }
    if rows.iter().any(|r| !r["train_recipe_step"].is_null()) {
        println!();
        println!("training step of the recipe (lanes x bptt samples; ms): forward, backward, gradients + Adam; samples/s");
        for r in rows.iter().filter(|r| !r["train_recipe_step"].is_null()) {
            let w = &r["train_recipe_step"];
            println!(
                "{:<17} {} {}x{} {:>9.1} {:>9.1} {:>9.1} {:>9.0}",
                row_label(r),
                w["backend"].as_str().unwrap_or("flex"),
                w["lanes"],
                w["bptt"],
                f(&w["phases_ms"]["forward"]),
                f(&w["phases_ms"]["backward"]),
                f(&w["phases_ms"]["gradients_and_adam"]),
                f(&w["samples_per_s"])
            );
        }
    }
    if let Some(mm) = doc["matmul"].as_array() {
        println!();
        println!(
            "matrix products of a training step (GFLOP/s): nn = X.W (forward), tn = Xt.G (weight gradient), nt = G.Wt (input gradient)"
        );
        for m in mm {
            println!(
                "{:<21} {:>5} x {:>4} x {:>4} {:>3} {:>8.1}",
                m["layer"].as_str().unwrap_or(""),
                m["m"],
                m["k"],
                m["n"],
                m["form"].as_str().unwrap_or(""),
                f(&m["gflops"])
            );
        }
    }
    for t in doc["targets"].as_array().cloned().unwrap_or_default() {
        let ratio = t["istar_over_goal"].as_f64();
        println!(
            "\ntarget ({}, {}, {}): iSTAR p50 {:.2} ms {} 5 ms; iSTAR / goal = {}",
            t["size"].as_str().unwrap_or(""),
            t["layout"].as_str().unwrap_or(""),
            if t["one_core"] == true { "one core" } else { "more than one core" },
            f(&t["istar_p50_ms"]),
            if t["under_5_ms"] == true { "<" } else { ">=" },
            ratio.map(|r| format!("{r:.2} ({} 1.3)", if r <= 1.3 { "<=" } else { ">" })).unwrap_or_else(|| "- (goal not timed)".into())
        );
    }
    if let Some(s) = doc["simulator"].as_object() {
        println!();
        println!(
            "simulator: {:.0} physics steps/s on the fullest scene ({} bodies); {:.2} expert episodes/s",
            f(&s["physics_steps_per_s"]["median"]),
            s["fullest_scene"]["rigid_bodies"],
            f(&s["expert_episodes_per_s"]["median"])
        );
        if let Some(c) = s["closed_loop_episodes_per_s"].as_object() {
            for (k, v) in c {
                println!("closed loop, place-lid-closed: {:>7.3} episodes/s  {k}", f(&v["median"]));
            }
        }
    }
}
