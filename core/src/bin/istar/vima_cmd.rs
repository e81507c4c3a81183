//! `istar vima ...`: the VIMA-style suite (oracle success per task and level).
use clap::{Args, Subcommand};
use istar_core::vima::{episodes, oracle_episode, Level, Split, VimaInstance, VimaSpec, VimaTask};
use serde_json::json;
use std::time::Instant;

#[derive(Subcommand)]
pub enum VimaCommand {
    /// Run the oracle on seeded episodes of every level and print its success per task and level.
    Expert(VimaExpertArgs),
    /// Run the oracle on one episode and print what it did: prompt, primitives, goals, end poses.
    Episode(VimaEpisodeArgs),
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
    /// Master seed of the splits (`vima::levels::episodes`).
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
    }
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
            d.colour, d.shape, d.size, p.x, p.y, p.yaw.to_degrees(), f[0], f[1], f[2], f[3].to_degrees()
        );
    }
    for (k, s) in inst.stages.iter().enumerate() {
        println!("  stage {k}: {}", serde_json::to_string(&s.goals).map_err(|e| e.to_string())?);
    }
    for (k, s) in ep.steps.iter().enumerate() {
        let (p, q) = (s.primitive.pick, s.primitive.place);
        println!(
            "  step {k}: pick ({:.3}, {:.3}, {:.0}°) place ({:.3}, {:.3}, {:.0}°) picked {:?} stages reached {}",
            p.x, p.y, p.yaw.to_degrees(), q.x, q.y, q.yaw.to_degrees(), s.picked, s.reached
        );
    }
    println!("success: {}  primitives {}/{}  ik failures {}  violated {}", ep.success, ep.steps.len(), ep.horizon, ep.ik_failures, ep.progress.violated);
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
    let mut table: Vec<(VimaTask, Vec<Option<(usize, usize)>>)> = Vec::new();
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
