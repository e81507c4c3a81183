//! The browser demo in real headless Chromium: builds the wasm (`scripts/build-web.sh`, dev
//! profile), computes the native reference for the parity check with `istar-core` on Flex,
//! then runs `tests/browser/run.mjs` (playwright-core driving /usr/bin/chromium, WebGPU from
//! SwiftShader). Screenshots and results go to `out/browser/` (`ISTAR_ARTIFACTS` to move them).
//!
//! What it asserts (see run.mjs): the page loads on WebGPU and a lid-closed Place episode
//! succeeds with iSTAR, its timeline showing "open ..." before "put ..."; with WebGPU off the
//! CPU fallback runs the same episode; embed.html's two widgets both run; an unknown word,
//! weights that fail to load and a missing adapter each give a visible message and the page
//! keeps working; the browser's model outputs match these native ones within 1e-3; the page's
//! evaluation mode plays `istar eval`'s episodes (its horizons exactly; its results but where the
//! closed loop amplifies wasm's rounding into another outcome, at most two seeds in six); the
//! widget's npm package (`scripts/package-widget.sh`, then `npm pack`), installed into a blank
//! site outside `www/`, plays an episode to its end from its own files.
use burn::tensor::{Device, Tensor};
use istar_core::data::features::{step_input, suite_config, ModelSize};
use istar_core::data::vocab::Vocab;
use istar_core::model::tensors::to_vec;
use istar_core::model::{weights, ActionPrediction, IstarModel, Method, StepExtras, StepOutput};
use istar_core::robot::observation::Observation;
use istar_core::sim::tasks::{Task, TaskSpec, Variant};
use istar_core::train::eval::{self, EvalConfig, VALIDATION_SEED_BASE};
use serde_json::{json, Value};
use std::path::{Path, PathBuf};
use std::process::Command;

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("..")
}

fn values(out: &StepOutput) -> Value {
    let action = match &out.action {
        ActionPrediction::Chunk(t) => to_vec(t.clone()),
        ActionPrediction::Bins(b) => to_vec(Tensor::cat(b.clone(), 1)),
    };
    let sub = out.subprompt.as_ref().map(|s| to_vec(s.clone())).unwrap_or_default();
    let (a, o, att) = match &out.graph {
        Some(g) => (to_vec(g.attr_gate.clone()), to_vec(g.order_gate.clone()), to_vec(g.attention.clone())),
        None => (vec![], vec![], vec![]),
    };
    json!({ "action": action, "subprompt": sub, "attr_gate": a, "order_gate": o, "attention": att })
}

/// The native side of the browser's `probe` (web/src/probe.rs): two steps on the first
/// observation of a seeded scene.
fn native_probe(model: &IstarModel, variant: Variant, seed: u64) -> Value {
    let task = Task::new(&TaskSpec::new(variant, seed)).expect("task");
    let world = task.build().expect("world");
    let obs = Observation::of(&world);
    let vocab = Vocab::suite();
    let input = step_input(&obs, vocab.encode(&task.prompt, &obs).expect("prompt"));
    let subs: Vec<_> = task.full_plan().iter().flat_map(|s| vocab.encode(&s.prompt, &obs).unwrap_or_default()).collect();
    let subs = vec![subs];
    let extras = StepExtras { subtasks: Some(&subs), teacher_subprompts: None, policy_teacher: None };
    let batch = std::slice::from_ref(&input);
    let first = model.step(batch, None, extras).expect("step 1");
    let second = model.step(batch, first.state.clone(), extras).expect("step 2");
    json!({ "input": input, "steps": [values(&first), values(&second)] })
}

fn parity_reference(dir: &Path) {
    std::fs::create_dir_all(dir).unwrap();
    let dev = Device::flex();
    let (variant, seed) = (Variant::PlaceLidClosed, 3u64);
    let mut cases = Vec::new();
    // A freshly initialised iSTAR (every module on), written and read back as a weight file.
    let model = IstarModel::init(&suite_config(Method::Istar, ModelSize::Small), &dev).expect("init");
    let bytes = weights::to_bytes(&model).expect("to_bytes");
    std::fs::write(dir.join("init-istar.istar"), &bytes).unwrap();
    let model = weights::from_bytes(&bytes, &dev, None).expect("from_bytes");
    let mut case = native_probe(&model, variant, seed);
    case["name"] = json!("init-istar");
    case["weights"] = json!("init-istar.istar");
    cases.push(case);
    // Every shipped model.
    let shipped = std::fs::read_dir(root().join("weights")).into_iter().flatten().flatten();
    for entry in shipped {
        let p = entry.path();
        if p.extension().and_then(|e| e.to_str()) != Some("istar") {
            continue;
        }
        let name = p.file_stem().unwrap().to_string_lossy().to_string();
        let bytes = std::fs::read(&p).unwrap();
        let model = weights::from_bytes(&bytes, &dev, None).unwrap_or_else(|e| panic!("{}: {e}", p.display()));
        std::fs::write(dir.join(format!("{name}.istar")), &bytes).unwrap();
        let mut case = native_probe(&model, variant, seed);
        case["name"] = json!(name);
        case["weights"] = json!(format!("{name}.istar"));
        cases.push(case);
    }
    for c in &mut cases {
        c["variant"] = json!(variant.name());
        c["seed"] = json!(seed);
    }
    std::fs::write(dir.join("parity.json"), serde_json::to_string(&json!({ "cases": cases })).unwrap()).unwrap();
    // The page's evaluation mode against `istar eval`: the shipped iSTAR on the first
    // validation seeds of lid-closed Place, per seed.
    let cfg = EvalConfig {
        variants: vec![Variant::PlaceLidClosed],
        episodes: EVAL_MODE_SEEDS,
        seed_base: VALIDATION_SEED_BASE,
        threads: 2,
        ..EvalConfig::default()
    };
    let bytes = std::fs::read(root().join("weights/istar-small.istar")).expect("the shipped iSTAR");
    let results = eval::evaluate(&bytes, &cfg, &|_, _| {}).expect("native evaluation");
    let episodes: Vec<Value> = results
        .iter()
        .map(|r| json!({ "seed": r.seed, "success": r.success, "chunks": r.chunks, "expert_chunks": r.expert_chunks }))
        .collect();
    let reference = json!({ "method": "istar", "variant": "place-lid-closed", "episodes": episodes });
    std::fs::write(dir.join("eval.json"), serde_json::to_string(&reference).unwrap()).unwrap();
}

/// Validation seeds the page's evaluation mode plays in the test, beside `istar eval`.
const EVAL_MODE_SEEDS: usize = 6;

fn need(cond: bool, what: &str) {
    assert!(cond, "{what} is missing: run `bash scripts/setup.sh`");
}

#[test]
fn browser_demo_in_headless_chromium() {
    let root = root();
    let tools = std::env::var("ISTAR_TOOLS")
        .map(PathBuf::from)
        .unwrap_or_else(|_| PathBuf::from(std::env::var("HOME").unwrap_or_default()).join(".cache/istar-tools"));
    need(Path::new(&std::env::var("ISTAR_CHROMIUM").unwrap_or("/usr/bin/chromium".into())).exists(), "chromium");
    need(tools.join("bin/wasm-bindgen").exists(), "wasm-bindgen-cli");
    need(tools.join("bin/wasm-pack").exists(), "wasm-pack");
    need(root.join("www/node_modules/playwright-core").exists(), "www/node_modules (npm ci)");
    need(root.join("www/node_modules/three").exists(), "three.js (npm ci)");

    // The WebGPU build (www/pkg/) and the CPU-only one (www/pkg-cpu/) the page loads where it
    // will not use WebGPU.
    for features in ["webgpu", "cpu"] {
        let build = Command::new("bash")
            .arg(root.join("scripts/build-web.sh"))
            .env("ISTAR_WEB_FEATURES", features)
            .current_dir(&root)
            .status()
            .expect("bash runs");
        assert!(build.success(), "building the {features} wasm failed");
    }

    let artifacts = std::env::var("ISTAR_ARTIFACTS").map(PathBuf::from).unwrap_or_else(|_| root.join("out/browser"));
    let parity = artifacts.join("parity");
    parity_reference(&parity);

    // The widget's npm package (`wasm-pack build web --target web` of the dev build compiled
    // above, with the element, three.js and the weights), packed as a site owner installs it.
    let package = artifacts.join("package");
    let built = Command::new("bash")
        .arg(root.join("scripts/package-widget.sh"))
        .arg(&package)
        .env("ISTAR_WEB_PROFILE", "dev")
        .current_dir(&root)
        .status()
        .expect("bash runs");
    assert!(built.success(), "scripts/package-widget.sh failed");
    let packed = Command::new("npm")
        .args(["pack", "--loglevel=error", "--pack-destination"])
        .arg(&artifacts)
        .current_dir(&package)
        .output()
        .expect("npm runs");
    assert!(packed.status.success(), "npm pack failed: {}", String::from_utf8_lossy(&packed.stderr));
    let tarball = String::from_utf8_lossy(&packed.stdout).lines().last().unwrap_or_default().trim().to_string();
    let tarball = artifacts.join(&tarball);
    assert!(tarball.is_file(), "npm pack wrote no tarball: {}", tarball.display());

    let out = Command::new("node")
        .arg(root.join("tests/browser/run.mjs"))
        .current_dir(&root)
        .env("ISTAR_ARTIFACTS", &artifacts)
        .env("ISTAR_PARITY", &parity)
        .env("ISTAR_PACKAGE", &tarball)
        .output()
        .expect("node runs");
    let stdout = String::from_utf8_lossy(&out.stdout);
    let stderr = String::from_utf8_lossy(&out.stderr);
    println!("{stdout}");
    eprintln!("{stderr}");
    assert!(out.status.success(), "browser tests failed:\n{stderr}\nresults: {}", artifacts.join("results.json").display());
}
