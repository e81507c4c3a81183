//! The shipped default weights (`weights/*.istar`, made by the command in the README): they
//! load, are the methods and size their names say, are small, and solve held-out seeded
//! episodes of the lid-closed Place variant in closed loop in the simulator.
use burn::tensor::Device;
use istar_core::data::features::ModelSize;
use istar_core::model::{weights, Method};
use istar_core::sim::tasks::Variant;
use istar_core::train::eval::{self, EvalConfig, EVAL_SEED_BASE};
use istar_core::train::TrainConfig;
use std::path::PathBuf;

fn shipped(name: &str) -> Vec<u8> {
    let p = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../weights").join(name);
    std::fs::read(&p).unwrap_or_else(|e| panic!("the shipped weights {} must be on main: {e}", p.display()))
}

/// Solved episodes of `variant` out of the first `n` held-out seeds.
fn solved(bytes: &[u8], variant: Variant, n: usize) -> (usize, Vec<u64>) {
    let cfg = EvalConfig { variants: vec![variant], episodes: n, seed_base: EVAL_SEED_BASE, threads: 2, ..EvalConfig::default() };
    let results = eval::evaluate(bytes, &cfg, &|_, _| {}).expect("the shipped weights evaluate");
    let failed = results.iter().filter(|r| !r.success).map(|r| r.seed).collect();
    (results.iter().filter(|r| r.success).count(), failed)
}

#[test]
fn shipped_weights_are_the_small_models_and_well_under_20_mb() {
    let mut total = 0;
    let shipped_models = [("istar-small.istar", Method::Istar), ("goal-small.istar", Method::Goal), ("subs-small.istar", Method::Subs)];
    for (file, method) in shipped_models {
        let bytes = shipped(file);
        total += bytes.len();
        // The files were trained before the recipe's pad target existed (`w_pad`, a training-only
        // loss weight); everything that shapes the network is today's default.
        let want = TrainConfig::new(method, ModelSize::Small, 0).model_config().with_w_pad(0.0);
        weights::from_bytes(&bytes, &Device::flex(), Some(&want))
            .unwrap_or_else(|e| panic!("{file} is not the small {} model of the suite: {e}", method.name()));
    }
    assert!(total < 18 << 20, "the shipped weights take {:.1} MB", total as f64 / (1 << 20) as f64);
}

// Measured with `istar eval --weights weights/istar-small.istar weights/goal-small.istar weights/subs-small.istar
// --variant place-lid-closed --episodes 20` (the same seeds): iSTAR solves 12 of these 20
// episodes, the goal-only baseline 10, `subs` 11 (docs/results/realworld-place.md has the full
// comparison). The
// thresholds leave room for floating-point differences between CPUs, which a closed loop
// amplifies, and fail if a policy stops solving the task.

/// iSTAR opens the lid it sees closed and then puts the block in, on held-out scenes.
#[test]
fn shipped_istar_solves_held_out_lid_closed_place_episodes() {
    let (ok, failed) = solved(&shipped("istar-small.istar"), Variant::PlaceLidClosed, 20);
    assert!(ok >= 5, "iSTAR solved {ok} of 20 held-out lid-closed Place episodes (failed seeds {failed:?})");
}

#[test]
fn shipped_goal_baseline_solves_held_out_lid_closed_place_episodes() {
    let (ok, failed) = solved(&shipped("goal-small.istar"), Variant::PlaceLidClosed, 20);
    assert!(ok >= 5, "the goal-only baseline solved {ok} of 20 held-out lid-closed Place episodes (failed seeds {failed:?})");
}

#[test]
fn shipped_subtask_concatenating_baseline_solves_held_out_lid_closed_place_episodes() {
    let (ok, failed) = solved(&shipped("subs-small.istar"), Variant::PlaceLidClosed, 20);
    assert!(ok >= 5, "the subs baseline solved {ok} of 20 held-out lid-closed Place episodes (failed seeds {failed:?})");
}
