//! The shipped default weights (`weights/*.istar`, made by the commands in the README): they
//! load, are the methods and size their names say, are small, and each solves held-out seeded
//! episodes of the variants it learned in closed loop in the simulator, above floors that fail
//! when a policy stops solving what it learned.
use burn::tensor::Device;
use istar_core::data::features::ModelSize;
use istar_core::model::{weights, Method};
use istar_core::sim::tasks::Variant;
use istar_core::train::eval::{self, EvalConfig, VALIDATION_SEED_BASE};
use istar_core::train::TrainConfig;
use std::path::PathBuf;

fn shipped(name: &str) -> Vec<u8> {
    let p = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../weights").join(name);
    std::fs::read(&p).unwrap_or_else(|e| panic!("the shipped weights {} must be on main: {e}", p.display()))
}

#[test]
fn shipped_weights_are_the_small_models_and_well_under_20_mb() {
    let mut total = 0;
    let shipped_models = [("istar-small.istar", Method::Istar), ("goal-small.istar", Method::Goal), ("subs-small.istar", Method::Subs)];
    for (file, method) in shipped_models {
        let bytes = shipped(file);
        total += bytes.len();
        let want = TrainConfig::new(method, ModelSize::Small, 0).model_config();
        weights::from_bytes(&bytes, &Device::flex(), Some(&want))
            .unwrap_or_else(|e| panic!("{file} is not the small {} model of the suite: {e}", method.name()));
    }
    assert!(total < 18 << 20, "the shipped weights take {:.1} MB", total as f64 / (1 << 20) as f64);
}

/// Episodes per variant: the first validation seeds (from 500,000), which no training run,
/// DAgger round or test figure uses.
const EPISODES: usize = 5;

/// Plays `EPISODES` validation seeds of every variant and checks the solved counts against
/// `floors` (per variant, in `Variant::ALL` order) and `total` (all variants together).
fn check(file: &str, what: &str, floors: [usize; 10], total: usize) {
    let cfg = EvalConfig {
        variants: Variant::ALL.to_vec(),
        episodes: EPISODES,
        seed_base: VALIDATION_SEED_BASE,
        threads: 2,
        ..EvalConfig::default()
    };
    let results = eval::evaluate(&shipped(file), &cfg, &|_, _| {}).expect("the shipped weights evaluate");
    let mut short = Vec::new();
    let mut solved = 0;
    for (v, floor) in Variant::ALL.iter().zip(floors) {
        let mine: Vec<_> = results.iter().filter(|r| r.variant == *v).collect();
        let ok = mine.iter().filter(|r| r.success).count();
        solved += ok;
        if ok < floor {
            let failed: Vec<u64> = mine.iter().filter(|r| !r.success).map(|r| r.seed).collect();
            short.push(format!("{}: {ok} of {EPISODES}, floor {floor} (failed seeds {failed:?})", v.name()));
        }
    }
    assert!(
        short.is_empty() && solved >= total,
        "{what} solved {solved} of {} (floor {total}); below its floors: {short:?}",
        10 * EPISODES
    );
}

// Measured on the same seeds, per variant in `Variant::ALL` order (open-lid, close-lid, stack,
// the two pours, place-and-close, lid-closed and lid-open Place, the two Stack & Place), for
// the recipe's seed-0 runs (without the phase shifts), as shipped:
// all three in int8 with one scale per 32, converted from their half-precision files as
// `bash scripts/realworld.sh ship` writes them (after docs/results/int8-paired.md and, for
// iSTAR, int8-pooled.md):
// - iSTAR 5 5 5 5 5 4 5 5 3 4, 46 of 50 (`istar eval --weights istar=weights/istar-small.istar
//   --seed 500000 --episodes 5`; its half-precision file solved 43 of the same 50);
// - goal 5 5 4 5 5 5 5 5 2 0, 41 of 50; subs 5 5 5 5 5 5 5 5 1 4, 45 of 50 (`istar eval
//   --weights goal=weights/goal-small.istar subs=weights/subs-small.istar --seed 500000
//   --episodes 5`).
// Each floor is 2 below the measured count (never below 0), and the total floor 60% of the
// measured total (rounded down): room for the floating-point differences between CPUs that a
// closed loop amplifies, and a failure when a policy stops solving what it learned.

#[test]
fn shipped_istar_solves_held_out_episodes_of_what_it_learned() {
    check("istar-small.istar", "iSTAR", [3, 3, 3, 3, 3, 2, 3, 3, 1, 2], 27);
}

#[test]
fn shipped_goal_baseline_solves_held_out_episodes_of_what_it_learned() {
    check("goal-small.istar", "the goal-only baseline", [3, 3, 2, 3, 3, 3, 3, 3, 0, 0], 24);
}

#[test]
fn shipped_subtask_concatenating_baseline_solves_held_out_episodes_of_what_it_learned() {
    check("subs-small.istar", "the subs baseline", [3, 3, 3, 3, 3, 3, 3, 3, 0, 2], 27);
}
