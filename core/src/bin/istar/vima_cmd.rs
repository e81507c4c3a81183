//! `istar vima ...`: the VIMA-style suite (oracle success per task and level).
use clap::{Args, Subcommand};
use istar_core::train::vima::{markdown, run_table, TableConfig, ROWS};
use istar_core::vima::{episodes, oracle_episode, Level, Split, VimaInstance, VimaSpec, VimaTask};
use serde_json::json;
use std::time::Instant;

#[derive(Subcommand)]
pub enum VimaCommand {
    /// Run the oracle on seeded episodes of every level and print its success per task and level.
    Expert(VimaExpertArgs),
    /// Run the oracle on one episode and print what it did: prompt, primitives, goals, end poses.
    Episode(VimaEpisodeArgs),
    /// Train the paper's Table 1 rows on oracle demonstrations and evaluate them at L1-L4:
    /// writes the L1-L4 table, the per-task tables and the Enc vs Enc-Dec comparison.
    Table(VimaTableArgs),
    /// Evaluate one VIMA-style weight file at L1-L4 (success per task and level).
    Eval(VimaEvalArgs),
}

#[derive(Args)]
pub struct VimaTableArgs {
    /// Rows, comma-separated (vima-small, vima-large, stacked, no-graph, no-align, no-entropy,
    /// istar, istar-encdec); all when not given.
    #[arg(long, value_delimiter = ',')]
    rows: Vec<String>,
    /// Training tasks, comma-separated (the twelve seen tasks when not given).
    #[arg(long, value_delimiter = ',')]
    tasks: Vec<String>,
    /// Oracle demonstrations per training task.
    #[arg(long, default_value_t = 400)]
    demos: usize,
    /// Evaluation episodes per task and level.
    #[arg(long, default_value_t = 20)]
    eval_episodes: usize,
    /// Levels, comma-separated (L1-L4 when not given).
    #[arg(long, value_delimiter = ',')]
    levels: Vec<String>,
    /// Optimizer steps per row.
    #[arg(long, default_value_t = 1000)]
    steps: usize,
    /// Batch size (episodes played side by side).
    #[arg(long, default_value_t = 32)]
    lanes: usize,
    /// Peak learning rate.
    #[arg(long, default_value_t = 1e-3)]
    lr: f64,
    /// Seed of the splits (demonstrations and evaluation scenes).
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Master seed of the evaluation scenes instead of --seed: 500000 for validation (every
    /// choice), 1000000 for the test table (played once per reported model).
    #[arg(long)]
    eval_seed: Option<u64>,
    /// Seed of the initialisation and of the episode order.
    #[arg(long, default_value_t = 0)]
    train_seed: u64,
    /// Tiny models instead of the rows' sizes (a quick check of the whole pipeline).
    #[arg(long)]
    tiny: bool,
    /// Gaussian smoothing of the bin targets, in bins (standard deviation; headings wrap
    /// around); 0 = VIMA's one-hot targets.
    #[arg(long, default_value_t = 0.0)]
    bin_sigma: f32,
    /// L2 weight decay of every row's training, so that embeddings no sample uses shrink
    /// instead of staying at their random initialisation (0 = none).
    #[arg(long, default_value_t = 0.0)]
    weight_decay: f64,
    /// The action head of every row: `bins` (VIMA's absolute position and heading bins) or
    /// `pointer` (each pose points at an object token and adds an offset; a documented
    /// deviation from VIMA's head).
    #[arg(long, default_value = "bins")]
    head: String,
    /// Weight of the pad target on the projected subprompt's tokens past the true subtask (the
    /// real-world recipe's 1: the policy never reads an unsupervised tail); 0 leaves the tail
    /// unsupervised, as the first table did.
    #[arg(long, default_value_t = 1.0)]
    w_pad: f64,
    /// Worker threads for demonstrations and evaluation (default: all cores).
    #[arg(long)]
    threads: Option<usize>,
    /// Folder of the runs: one folder per row (a row done before, with the same settings, is
    /// read back, so an interrupted table resumes).
    #[arg(long, default_value = "runs/vima")]
    out: std::path::PathBuf,
    /// Write the markdown report here, and its JSON document beside it (`.json`).
    #[arg(long)]
    report: Option<std::path::PathBuf>,
    /// Print one JSON document instead of the table.
    #[arg(long)]
    json: bool,
}

#[derive(Args)]
pub struct VimaEvalArgs {
    /// A weight file trained on the VIMA-style suite (`istar vima table` writes
    /// `<out>/<row>/model.istar`).
    #[arg(long)]
    weights: std::path::PathBuf,
    /// Episodes per task and level.
    #[arg(long, default_value_t = 20)]
    episodes: usize,
    /// Levels, comma-separated (L1-L4 when not given).
    #[arg(long, value_delimiter = ',')]
    levels: Vec<String>,
    /// Tasks, comma-separated (all of each level when not given).
    #[arg(long, value_delimiter = ',')]
    tasks: Vec<String>,
    /// Seed of the splits.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Worker threads (default: all cores).
    #[arg(long)]
    threads: Option<usize>,
    /// A diagnostic for the Enc-Dec projector: teacher-force it with the oracle's next subtask,
    /// as in training, instead of letting it generate its subprompt.
    #[arg(long)]
    teacher_subprompts: bool,
    /// Print one JSON document instead of the table.
    #[arg(long)]
    json: bool,
}

#[derive(Args)]
pub struct VimaEpisodeArgs {
    /// The task (VIMA-Bench name).
    #[arg(long)]
    task: String,
    /// The split whose objects it draws (train, L1, L2, L3, L4).
    #[arg(long, default_value = "L1")]
    level: String,
    /// The episode's own seed (as `vima expert` lists failed seeds).
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Print the whole episode record as one JSON document.
    #[arg(long)]
    json: bool,
}

#[derive(Args)]
pub struct VimaExpertArgs {
    /// Tasks, comma-separated (VIMA-Bench names, e.g. rotate,follow_order); all when not given.
    #[arg(long, value_delimiter = ',')]
    tasks: Vec<String>,
    /// Levels, comma-separated (train, L1, L2, L3, L4); L1-L4 when not given.
    #[arg(long, value_delimiter = ',')]
    levels: Vec<String>,
    /// Episodes per task and level.
    #[arg(long, default_value_t = 100)]
    episodes: usize,
    /// Master seed of the splits (`vima::tasks::episodes`).
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Print one JSON document instead of the table.
    #[arg(long)]
    json: bool,
}

pub fn run(c: VimaCommand) -> Result<(), String> {
    match c {
        VimaCommand::Expert(a) => expert(a),
        VimaCommand::Episode(a) => episode(a),
        VimaCommand::Table(a) => table(a),
        VimaCommand::Eval(a) => eval(a),
    }
}

fn parse_tasks(v: &[String]) -> Result<Vec<VimaTask>, String> {
    v.iter().map(|t| t.trim().parse::<VimaTask>().map_err(|e| e.to_string())).collect()
}

fn parse_levels(v: &[String]) -> Result<Vec<Level>, String> {
    if v.is_empty() {
        return Ok(Level::ALL.to_vec());
    }
    v.iter()
        .map(|l| match l.trim().parse::<Split>().map_err(|e| e.to_string())? {
            Split::Eval(l) => Ok(l),
            Split::Train => Err("--levels: 'train' is not an evaluation level (L1, L2, L3, L4)".to_string()),
        })
        .collect()
}

fn threads(t: Option<usize>) -> usize {
    t.unwrap_or_else(|| std::thread::available_parallelism().map(|n| n.get()).unwrap_or(1)).max(1)
}

fn table(a: VimaTableArgs) -> Result<(), String> {
    let cfg = TableConfig {
        rows: if a.rows.is_empty() {
            ROWS.iter().map(|r| r.id.to_string()).collect()
        } else {
            a.rows.iter().map(|r| r.trim().to_string()).collect()
        },
        tasks: if a.tasks.is_empty() { VimaTask::SEEN.to_vec() } else { parse_tasks(&a.tasks)? },
        demos_per_task: a.demos,
        eval_per_task: a.eval_episodes,
        levels: parse_levels(&a.levels)?,
        steps: a.steps,
        lanes: a.lanes,
        lr: a.lr,
        data_seed: a.seed,
        eval_seed: a.eval_seed,
        train_seed: a.train_seed,
        tiny: a.tiny,
        threads: threads(a.threads),
        bin_sigma: a.bin_sigma,
        weight_decay: a.weight_decay,
        pointer: match a.head.as_str() {
            "bins" => false,
            "pointer" => true,
            other => return Err(format!("--head takes bins or pointer, not '{other}'")),
        },
        w_pad: a.w_pad,
    };
    if istar_core::train::vima::BUILD == "debug" {
        eprintln!("WARNING: this is a debug build of istar: the table trains and plays several times slower than a release build (cargo build --release), and its report says so");
    }
    let rows = cfg.validate()?;
    for r in &rows {
        cfg.train_config(r).validate().map_err(|e| e.to_string())?;
    }
    if let Some(p) = &a.report {
        if let Some(dir) = p.parent().filter(|d| !d.as_os_str().is_empty()) {
            std::fs::create_dir_all(dir).map_err(|e| format!("cannot create {}: {e}", dir.display()))?;
        }
    }
    let quiet = a.json;
    let start = Instant::now();
    let report = run_table(&cfg, &a.out, &mut |row, what| {
        if !quiet {
            eprintln!("[{:>6.0} s] {row}: {what}", start.elapsed().as_secs_f64());
        }
    })?;
    let command = std::env::args().map(|s| if s.contains(' ') { format!("'{s}'") } else { s }).collect::<Vec<_>>().join(" ");
    let md = markdown(&report, &command);
    if let Some(p) = &a.report {
        std::fs::write(p, &md).map_err(|e| format!("cannot write {}: {e}", p.display()))?;
        let j = p.with_extension("json");
        std::fs::write(&j, serde_json::to_vec_pretty(&report.summary()).expect("serialises"))
            .map_err(|e| format!("cannot write {}: {e}", j.display()))?;
    }
    if a.json {
        println!("{}", report.summary());
    } else {
        println!("{md}");
    }
    Ok(())
}

fn eval(a: VimaEvalArgs) -> Result<(), String> {
    if a.episodes == 0 {
        return Err("--episodes must be at least 1".into());
    }
    let levels = parse_levels(&a.levels)?;
    let tasks = parse_tasks(&a.tasks)?;
    let bytes = std::fs::read(&a.weights).map_err(|e| format!("cannot read {}: {e}", a.weights.display()))?;
    let start = Instant::now();
    let results = istar_core::train::vima::evaluate(
        &bytes,
        &levels,
        (!tasks.is_empty()).then_some(tasks.as_slice()),
        a.episodes,
        a.seed,
        threads(a.threads),
        a.teacher_subprompts,
        &|_, _| {},
    )
    .map_err(|e| format!("{}: {e}", a.weights.display()))?;
    let secs = start.elapsed().as_secs_f64();
    let mut cells: Vec<(VimaTask, Level, usize, usize)> = Vec::new();
    for r in &results {
        match cells.iter_mut().find(|c| c.0 == r.task && c.1 == r.level) {
            Some(c) => {
                c.2 += r.success as usize;
                c.3 += 1;
            }
            None => cells.push((r.task, r.level, r.success as usize, 1)),
        }
    }
    if a.json {
        let rows: Vec<_> = cells
            .iter()
            .map(|(t, l, k, n)| json!({ "task": t.name(), "level": l.name(), "successes": k, "episodes": n, "success_rate": *k as f64 / *n as f64 }))
            .collect();
        println!(
            "{}",
            json!({ "command": "vima eval", "weights": a.weights.display().to_string(), "rows": rows, "episodes": results, "seconds": secs })
        );
        return Ok(());
    }
    println!("{:<28} {:>5} {:>10}", "task", "level", "success");
    for (t, l, k, n) in &cells {
        println!("{:<28} {:>5} {:>10}", t.name(), l.name(), format!("{k}/{n}"));
    }
    for l in &levels {
        let (k, n) = cells.iter().filter(|c| c.1 == *l).fold((0, 0), |(a, b), c| (a + c.2, b + c.3));
        if n > 0 {
            println!("{:<28} {:>5} {:>10}", "all", l.name(), format!("{k}/{n} {:.1}%", 100.0 * k as f64 / n as f64));
        }
    }
    println!("({secs:.1} s)");
    Ok(())
}

fn episode(a: VimaEpisodeArgs) -> Result<(), String> {
    let task = a.task.parse::<VimaTask>().map_err(|e| e.to_string())?;
    let split = a.level.parse::<Split>().map_err(|e| e.to_string())?;
    let spec = VimaSpec::new(task, split, a.seed);
    let inst = VimaInstance::new(&spec).map_err(|e| e.to_string())?;
    let ep = oracle_episode(&spec).map_err(|e| e.to_string())?;
    if a.json {
        println!("{}", serde_json::to_string(&ep).map_err(|e| e.to_string())?);
        return Ok(());
    }
    println!("{task} ({split}, seed {}): \"{}\"", a.seed, ep.prompt_text);
    for (i, (d, p)) in inst.scene.objects.iter().enumerate() {
        let f = ep.final_poses[i];
        println!(
            "  object {i}: {} {} {:?}  start ({:.3}, {:.3}, {:.0}°)  end ({:.3}, {:.3}, z {:.3}, {:.0}°)",
            d.colour,
            d.shape,
            d.size,
            p.x,
            p.y,
            p.yaw.to_degrees(),
            f[0],
            f[1],
            f[2],
            f[3].to_degrees()
        );
    }
    for (k, s) in inst.stages.iter().enumerate() {
        println!("  stage {k}: {}", serde_json::to_string(&s.goals).map_err(|e| e.to_string())?);
    }
    for (k, s) in ep.steps.iter().enumerate() {
        let (p, q) = (s.primitive.pick, s.primitive.place);
        println!(
            "  step {k}: pick ({:.3}, {:.3}, {:.0}°) place ({:.3}, {:.3}, {:.0}°) picked {:?} stages reached {}",
            p.x,
            p.y,
            p.yaw.to_degrees(),
            q.x,
            q.y,
            q.yaw.to_degrees(),
            s.picked,
            s.reached
        );
    }
    println!(
        "success: {}  primitives {}/{}  ik failures {}  violated {}",
        ep.success,
        ep.steps.len(),
        ep.horizon,
        ep.ik_failures,
        ep.progress.violated
    );
    Ok(())
}

fn expert(a: VimaExpertArgs) -> Result<(), String> {
    if a.episodes == 0 {
        return Err("--episodes must be at least 1".into());
    }
    let tasks: Vec<VimaTask> = if a.tasks.is_empty() {
        VimaTask::ALL.to_vec()
    } else {
        a.tasks.iter().map(|t| t.trim().parse::<VimaTask>().map_err(|e| e.to_string())).collect::<Result<_, _>>()?
    };
    let splits: Vec<Split> = if a.levels.is_empty() {
        Level::ALL.iter().map(|l| Split::Eval(*l)).collect()
    } else {
        a.levels.iter().map(|l| l.trim().parse::<Split>().map_err(|e| e.to_string())).collect::<Result<_, _>>()?
    };
    let start = Instant::now();
    let mut rows = Vec::new();
    // Per task, the (successes, episodes) of each level it is played at.
    type Counts = Vec<Option<(usize, usize)>>;
    let mut table: Vec<(VimaTask, Counts)> = Vec::new();
    for &task in &tasks {
        let mut cells = Vec::new();
        for &split in &splits {
            if !split.tasks().contains(&task) {
                cells.push(None);
                continue;
            }
            let specs = episodes(split, task, a.seed, a.episodes).map_err(|e| e.to_string())?;
            let mut ok = 0;
            let mut failed = Vec::new();
            let mut steps = 0;
            let mut horizon = 0;
            for spec in &specs {
                let ep = oracle_episode(spec).map_err(|e| format!("{task} {split} seed {}: {e}", spec.seed))?;
                if ep.success {
                    ok += 1;
                } else {
                    failed.push(spec.seed);
                }
                steps += ep.steps.len();
                horizon += ep.horizon;
            }
            let n = specs.len();
            rows.push(json!({
                "task": task.name(), "level": split.name(), "episodes": n, "successes": ok,
                "success_rate": ok as f64 / n as f64, "mean_primitives": steps as f64 / n as f64,
                "mean_horizon": horizon as f64 / n as f64, "failed_seeds": failed,
            }));
            cells.push(Some((ok, n)));
        }
        table.push((task, cells));
    }
    let secs = start.elapsed().as_secs_f64();
    if a.json {
        println!(
            "{}",
            json!({ "command": "vima expert", "seed": a.seed, "episodes_per_cell": a.episodes,
                    "levels": splits.iter().map(|s| s.name()).collect::<Vec<_>>(), "rows": rows, "seconds": secs })
        );
        return Ok(());
    }
    print!("{:<28}", "task");
    for s in &splits {
        print!(" {:>12}", s.name());
    }
    println!();
    for (task, cells) in &table {
        print!("{:<28}", task.name());
        for c in cells {
            match c {
                Some((ok, n)) => print!(" {:>12}", format!("{ok}/{n} {:.0}%", 100.0 * *ok as f64 / *n as f64)),
                None => print!(" {:>12}", "-"),
            }
        }
        println!();
    }
    for r in &rows {
        let failed = r["failed_seeds"].as_array().map(|v| v.len()).unwrap_or(0);
        if failed > 0 {
            println!("{} {}: failed seeds {}", r["task"].as_str().unwrap_or(""), r["level"].as_str().unwrap_or(""), r["failed_seeds"]);
        }
    }
    println!("({secs:.1} s)");
    Ok(())
}
