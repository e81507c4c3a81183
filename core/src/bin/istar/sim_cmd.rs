//! `istar sim ...`: expert success table, pictures, simulator speed.
use super::{expert_episode, BenchArgs, ExpertArgs, RenderArgs};
use istar_core::bench::{self as istar_bench, median};
use istar_core::render::{self, View};
use istar_core::sim::tasks::Variant;
use istar_core::sim::world::PHYSICS_SUBSTEPS;
use istar_core::sim::World;
use serde_json::json;
use std::time::Instant;

/// `istar sim expert`: the per-variant success table of the scripted expert.
pub fn expert(a: ExpertArgs) -> Result<(), String> {
    if a.episodes == 0 {
        return Err("--episodes must be at least 1".into());
    }
    let variants = a.task.variants()?;
    let mut rows = Vec::new();
    let start = Instant::now();
    for v in variants {
        let mut ok = 0u64;
        let mut failed_seeds = Vec::new();
        let mut score_sum = 0u64;
        for i in 0..a.episodes {
            let seed = a.seed.checked_add(i).ok_or("seed out of range")?;
            let spec = a.task.spec(v, seed)?;
            let ep = expert_episode(&spec, &mut |_, _| {})?;
            if ep.success {
                ok += 1;
            } else {
                failed_seeds.push(seed);
            }
            score_sum += ep.score.total() as u64;
        }
        let rate = ok as f64 / a.episodes as f64;
        if !a.json {
            println!(
                "{:<24} {:>4}/{:<4} {:>6.1}%{}{}",
                v.name(),
                ok,
                a.episodes,
                100.0 * rate,
                if v.staged() { format!("   staged score {:>5.1}", score_sum as f64 / a.episodes as f64) } else { String::new() },
                if failed_seeds.is_empty() {
                    String::new()
                } else {
                    format!("   failed seeds {:?}", &failed_seeds[..failed_seeds.len().min(10)])
                }
            );
        }
        rows.push(json!({
            "variant": v.name(), "family": v.family(), "episodes": a.episodes, "successes": ok,
            "success_rate": rate, "mean_staged_score": v.staged().then(|| score_sum as f64 / a.episodes as f64),
            "failed_seeds": failed_seeds,
        }));
    }
    let secs = start.elapsed().as_secs_f64();
    if a.json {
        println!("{}", json!({ "command": "sim expert", "first_seed": a.seed, "variants": rows, "seconds": secs }));
    } else {
        println!("({secs:.1} s)");
    }
    Ok(())
}

/// `istar sim render`: a seeded expert episode drawn as pictures.
pub fn render(a: RenderArgs) -> Result<(), String> {
    let variant = match &a.task.variant {
        Some(v) => v.parse::<Variant>().map_err(|e| e.to_string())?,
        None => Variant::PlaceLidClosed,
    };
    let spec = a.task.spec(variant, a.seed)?;
    std::fs::create_dir_all(&a.out).map_err(|e| format!("creating {}: {e}", a.out.display()))?;
    let mut frames = Vec::new();
    let mut bands = Vec::new();
    let mut first: Option<Vec<render::Drawable>> = None;
    let mut table = [0u8; 3];
    let palette = [[214u8, 48, 49], [46, 160, 67], [45, 98, 214], [240, 200, 40], [136, 72, 190]];
    let ep = expert_episode(&spec, &mut |w: &World, d| {
        let items = w.drawables();
        table = w.background().table_rgb();
        if first.is_none() {
            first = Some(items.clone());
        }
        let band =
            d.and_then(|d| d.labels.as_ref()).and_then(|l| l.first()).map(|l| palette[l.index % palette.len()]).unwrap_or([40, 40, 40]);
        frames.push(items);
        bands.push(band);
    })?;
    let scene = render::render_scene(first.as_deref().unwrap_or(&[]), table, (1400, 600));
    let last = render::render_scene(frames.last().map(|f| f.as_slice()).unwrap_or(&[]), table, (1400, 600));
    let strip = render::render_strip(&frames, &bands, View::Top, (280, 240), 6, table);
    let side = render::render_strip(&frames, &bands, View::Side, (280, 200), 6, table);
    let paths = [
        ("scene_start", a.out.join("scene_start.png"), scene),
        ("scene_end", a.out.join("scene_end.png"), last),
        ("strip_top", a.out.join("strip_top.png"), strip),
        ("strip_side", a.out.join("strip_side.png"), side),
    ];
    for (_, p, img) in &paths {
        render::save_png(img, p).map_err(|e| format!("writing {}: {e}", p.display()))?;
    }
    if a.json {
        let files: serde_json::Map<String, serde_json::Value> =
            paths.iter().map(|(k, p, _)| (k.to_string(), json!(p.display().to_string()))).collect();
        println!(
            "{}",
            json!({ "command": "sim render", "variant": variant.name(), "seed": a.seed, "prompt": ep.prompt,
                    "plan": ep.plan, "success": ep.success, "staged_score": ep.score.stages, "files": files })
        );
    } else {
        println!("{} (seed {}): \"{}\"", variant.name(), a.seed, ep.prompt);
        println!("expert plan: {}", ep.plan.join(" -> "));
        println!("success: {}   ticks: {}", ep.success, ep.ticks);
        for (_, p, _) in &paths {
            println!("wrote {}", p.display());
        }
        println!("frame strip: one frame per policy query (1 s); the band colour is the active subtask");
    }
    Ok(())
}

/// `istar sim bench`: physics steps per second on the fullest scene while the expert
/// pours (drops moving, arm moving: the whole closed loop, planning included), and
/// expert episodes per second over the ten variants.
pub fn bench(a: BenchArgs) -> Result<(), String> {
    if a.repeats == 0 || a.episodes == 0 || a.pour_episodes == 0 {
        return Err("--repeats, --episodes and --pour-episodes must be at least 1".into());
    }
    let mut steps_per_s = Vec::new();
    let mut eps_per_s = Vec::new();
    let mut bodies = 0;
    for _ in 0..a.repeats {
        let speed = istar_bench::sim_speed(a.pour_episodes, a.episodes)?;
        steps_per_s.push(speed.physics_steps_per_s);
        eps_per_s.push(speed.expert_episodes_per_s);
        bodies = speed.rigid_bodies;
    }
    let machine = istar_bench::machine();
    let (s, e) = (median(&steps_per_s), median(&eps_per_s));
    if a.json {
        println!(
            "{}",
            serde_json::json!({
                "command": "sim bench", "machine": machine, "threads": 1, "repeats": a.repeats,
                "scene": { "variant": "pour-cup-to-container", "rigid_bodies": bodies, "episodes": a.pour_episodes },
                "physics_steps_per_s": { "median": s, "runs": steps_per_s },
                "control_hz_realtime_factor": s / (PHYSICS_SUBSTEPS as f64 * 125.0),
                "expert_episodes_per_s": { "median": e, "runs": eps_per_s, "episodes": a.episodes },
            })
        );
    } else {
        println!("machine: {machine}");
        println!("scene: pour-cup-to-container, {bodies} rigid bodies, expert pouring; 1 thread; median of {} runs", a.repeats);
        println!(
            "physics steps/s   {s:>10.0}   (dt = 4 ms, 2 per 125 Hz tick; closed loop incl. IK and expert: {:.0}x real time)",
            s / 250.0
        );
        println!("expert episodes/s {e:>10.2}   (over all ten variants)");
    }
    Ok(())
}
