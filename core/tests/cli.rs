//! The `istar` command line: JSON output, pictures, and clear refusals.
use std::process::Command;

fn istar(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_istar")).args(args).output().expect("istar runs")
}

#[test]
fn sim_expert_json_is_one_document_with_the_table() {
    let out = istar(&["sim", "expert", "--variant", "place-lid-open", "--episodes", "2", "--seed", "5", "--json"]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).expect("stdout is exactly one JSON document");
    let row = &v["variants"][0];
    assert_eq!(row["variant"], "place-lid-open");
    assert_eq!(row["episodes"], 2);
    assert_eq!(row["successes"], 2);
}

#[test]
fn sim_render_writes_pictures_a_person_can_open() {
    let dir = std::env::temp_dir().join(format!("istar-render-{}", std::process::id()));
    let out = istar(&["sim", "render", "--variant", "open-lid", "--seed", "1", "--out", dir.to_str().unwrap(), "--json"]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(v["success"], true);
    for key in ["scene_start", "scene_end", "strip_top", "strip_side"] {
        let path = v["files"][key].as_str().unwrap();
        let bytes = std::fs::read(path).unwrap();
        assert!(bytes.starts_with(b"\x89PNG"), "{path} is a PNG");
        assert!(bytes.len() > 2000, "{path} has content");
    }
    let _ = std::fs::remove_dir_all(dir);
}

#[test]
fn bad_input_is_refused_with_a_message_not_a_panic() {
    for args in [
        vec!["sim", "expert", "--variant", "juggle", "--episodes", "1"],
        vec!["sim", "expert", "--variant", "stack", "--object", "red banana", "--episodes", "1"],
        vec!["sim", "expert", "--variant", "stack", "--distractors", "7", "--episodes", "1"],
        vec!["sim", "expert", "--variant", "stack", "--background", "marble", "--episodes", "1"],
        vec!["sim", "expert", "--variant", "place-lid-open", "--episodes", "0"],
        vec!["sim", "expert", "--variant", "pour-cup-to-cup", "--drops", "3", "--episodes", "1"],
        vec!["sim", "expert", "--variant", "stack", "--object", "red cube", "--target", "red cube", "--episodes", "1"],
        vec!["sim", "expert", "--variant", "horizon-3", "--object", "red cube", "--episodes", "1"],
        // Refused before any demonstration is recorded.
        vec!["train", "--variants", "place-lid-closed", "--dagger-episodes", "30,stack=90", "--out", "/nonexistent-dir/runs"],
        vec!["train", "--variants", "horizon-7", "--out", "/nonexistent-dir/runs"],
        vec!["train", "--variants", "every-colour-held-out", "--out", "/nonexistent-dir/runs"],
        vec!["train", "--backend", "tpu", "--out", "/nonexistent-dir/runs"],
        vec!["sim", "expert", "--variant", "not-shape", "--target", "red cube", "--episodes", "1"],
    ] {
        let out = istar(&args);
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{args:?}: {err}");
        assert!(err.starts_with("error: "), "{args:?}: {err}");
        assert!(!err.contains("panicked"), "{args:?}: {err}");
    }
}

#[test]
fn bench_json_times_every_component_of_the_policy_query() {
    let out = istar(&[
        "bench",
        "--methods",
        "goal,istar",
        "--sizes",
        "tiny",
        "--queries",
        "4",
        "--warmup",
        "1",
        "--runs",
        "1",
        "--batch",
        "3",
        "--batch-reps",
        "1",
        "--train-batch",
        "2",
        "--train-steps",
        "1",
        "--no-sim",
        "--json",
    ]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).expect("stdout is exactly one JSON document");
    assert_eq!(v["threads"], 1);
    let models = v["models"].as_array().unwrap();
    assert_eq!(models.len(), 4, "goal, and iSTAR as shipped, on the shared trunk at full width and as two instances");
    let (goal, istar, wide, two) = (&models[0], &models[1], &models[2], &models[3]);
    assert_eq!(goal["method"], "goal");
    let build = |r: &serde_json::Value| (r["build"].as_str().map(String::from), r["layout"].as_str().map(String::from));
    assert_eq!(build(goal), (None, Some("one-instance".into())));
    assert_eq!(build(istar), (Some("shared".into()), Some("shared-trunk".into())));
    assert_eq!(build(wide), (Some("shared-wide".into()), Some("shared-trunk".into())));
    assert_eq!(build(two), (Some("separate".into()), Some("two-instances".into())));
    let width = |r: &serde_json::Value| r["prompt_width"].as_u64().unwrap();
    assert_eq!((width(istar) * 2, width(wide)), (width(goal), width(goal)), "the shipped iSTAR's prompt space is half as wide");
    // The backbone-alone figure needs a whole policy backbone, which the shared trunk splits.
    assert!(istar["policy_backbone_object_tokens"].is_null() && wide["policy_backbone_object_tokens"].is_null());
    assert!(two["policy_backbone_object_tokens"]["scene_objects_ms"].as_f64().unwrap() > 0.0);
    let p50 = istar["query_batch1"]["p50_ms"].as_f64().unwrap();
    assert!(p50 > 0.0 && p50 <= istar["query_batch1"]["p99_ms"].as_f64().unwrap());
    assert_eq!(istar["query_batch1"]["runs"][0]["n"], 4);
    // iSTAR runs every stage; the goal-only policy has no concepts, graph, projector or read-back.
    for stage in ["inputs", "prompt", "concepts", "graph", "projector", "policy", "head", "read-back", "insight"] {
        assert!(istar["components"][stage]["median_ms"].as_f64().unwrap() > 0.0, "iSTAR {stage}");
    }
    for stage in ["concepts", "graph", "projector", "read-back"] {
        assert!(goal["components"][stage].is_null(), "goal {stage}");
    }
    assert!(istar["batch"]["queries_per_s"].as_f64().unwrap() > 0.0);
    assert!(istar["train_step"]["median_ms"].as_f64().unwrap() > 0.0);
    // The recipe's step: 8 lanes x 4 queries; iSTAR (with memory) runs the slices in turn,
    // goal as one batch; samples/s is what the step time implies.
    for (r, in_turn) in [(istar, true), (goal, false)] {
        let w = &r["train_recipe_step"];
        assert_eq!((w["lanes"].as_u64(), w["bptt"].as_u64(), w["samples"].as_u64()), (Some(8), Some(4), Some(32)));
        assert_eq!(w["slices_in_turn"], in_turn);
        let ms = w["median_ms"].as_f64().unwrap();
        assert!((w["samples_per_s"].as_f64().unwrap() - 32e3 / ms).abs() < 1e-6 * (32e3 / ms));
        let phases: f64 = ["forward", "backward", "gradients_and_adam"].iter().map(|p| w["phases_ms"][*p].as_f64().unwrap()).sum();
        assert!(phases > 0.0 && phases <= 1.5 * ms, "the phases ({phases} ms) are parts of the step ({ms} ms)");
    }
    // Matrix products at the step's shapes: three layers, three operand forms each.
    let mm = v["matmul"].as_array().unwrap();
    assert_eq!(mm.len(), 9);
    assert!(mm.iter().all(|m| m["gflops"].as_f64().unwrap() > 0.0));
    let layouts: Vec<&str> = v["targets"].as_array().unwrap().iter().map(|t| t["layout"].as_str().unwrap()).collect();
    assert_eq!(layouts, ["shared", "shared-wide", "separate"]);
    let ratio = v["targets"][0]["istar_over_goal"].as_f64().unwrap();
    assert!((ratio - p50 / goal["query_batch1"]["p50_ms"].as_f64().unwrap()).abs() < 1e-9);
}

#[test]
fn bench_describe_lists_every_parameter_tensor() {
    let out = istar(&["bench", "--describe", "--methods", "istar,goal", "--sizes", "small"]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).expect("one JSON document");
    let models = v["models"].as_array().unwrap();
    assert_eq!(models.len(), 4, "iSTAR as shipped, on the shared trunk at full width and as two instances, and goal");
    for m in models {
        let tensors = m["tensors"].as_array().unwrap();
        let elements: u64 =
            tensors.iter().map(|t| t["shape"].as_array().unwrap().iter().map(|d| d.as_u64().unwrap()).product::<u64>()).sum();
        assert_eq!(elements, m["params"]["total"].as_u64().unwrap(), "{}: the tensors are the whole model", m["method"]);
        assert!(tensors.iter().all(|t| !t["path"].as_str().unwrap().is_empty() && !t["module"].as_str().unwrap().is_empty()));
    }
    let (istar, wide, two, goal) = (&models[0], &models[1], &models[2], &models[3]);
    let layouts: Vec<(&str, Option<&str>)> = models.iter().map(|m| (m["layout"].as_str().unwrap(), m["build"].as_str())).collect();
    assert_eq!(
        layouts,
        [
            ("shared-trunk", Some("shared")),
            ("shared-trunk", Some("shared-wide")),
            ("two-instances", Some("separate")),
            ("one-instance", None)
        ]
    );
    let c = &istar["config"];
    assert_eq!(c["prompt_dim"].as_u64().unwrap() * 2, c["d_model"].as_u64().unwrap(), "the shipped prompt space is half the width");
    assert_eq!((wide["config"]["prompt_dim"].as_u64(), goal["config"]["prompt_dim"].as_u64()), (Some(0), Some(0)));
    let (l, m, s) = (c["max_prompt_len"].as_u64().unwrap(), c["max_objects"].as_u64().unwrap(), c["subprompt_len"].as_u64().unwrap());
    assert_eq!(c["shared_layers"].as_u64().unwrap() * 2, c["n_layers"].as_u64().unwrap(), "the trunk is the lower half");
    assert_eq!(istar["policy_sequence"]["tokens"], s + m + 2, "subprompt, the trunk's object and proprio states, readout");
    assert_eq!(two["policy_sequence"]["tokens"], l + s + m + 2, "goal, subprompt, objects, proprio, readout");
    for pre in [istar, two] {
        assert_eq!(pre["pre_action_sequence"]["tokens"], l + m + 2, "goal, objects, proprio, a_(t-1)");
    }
    assert_eq!(goal["policy_sequence"]["tokens"], l + m + 2);
    assert!(goal["pre_action_sequence"].is_null());
    // The shared trunk saves the second instance's layers but not the graph and projector.
    let params = |v: &serde_json::Value| v["params"]["total"].as_u64().unwrap();
    assert!(params(goal) < params(istar) && params(istar) < params(wide) && params(wide) < params(two));
    let paths = |m: &serde_json::Value| -> Vec<String> {
        m["tensors"].as_array().unwrap().iter().map(|t| t["path"].as_str().unwrap().to_string()).collect()
    };
    let (narrow, full) = (paths(istar), paths(wide));
    for part in ["graph.gru.", "prompt.lift.", "concepts."] {
        assert!(narrow.iter().any(|p| p.starts_with(part)), "{part}: {narrow:?}");
    }
    assert!(!full.iter().any(|p| p.starts_with("prompt.lift.") || p.starts_with("concepts.")), "{full:?}");
    // Its graph and projector run in the prompt space: a GRU cell maps p to 3p.
    let gru = istar["tensors"].as_array().unwrap().iter().find(|t| t["path"] == "graph.gru.hidden.weight").unwrap();
    let p = c["prompt_dim"].as_u64().unwrap();
    assert_eq!(gru["shape"], serde_json::json!([p, 3 * p]));
}

#[test]
fn model_info_counts_parameters_in_every_layout() {
    let out = istar(&["model", "info", "--json"]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).expect("one JSON document");
    let rows = v["models"].as_array().unwrap();
    let row = |m: &str, s: &str, l: &str, narrow: bool| {
        rows.iter()
            .find(|r| r["method"] == m && r["size"] == s && r["layout"] == l && (r["config"]["prompt_dim"] != 0) == narrow)
            .unwrap_or_else(|| panic!("no {m} {s} {l} (narrow prompt: {narrow})"))
    };
    for size in ["small", "large"] {
        let goal = row("goal", size, "one-instance", false);
        let (shipped, wide, two) = (
            row("istar", size, "shared-trunk", true),
            row("istar", size, "shared-trunk", false),
            row("istar", size, "two-instances", false),
        );
        let p = |r: &serde_json::Value, k: &str| r["params"][k].as_u64().unwrap();
        // The two at full width have the same graph and projector; the shared trunk has no
        // second backbone, so beside them it is about the goal-only policy's size.
        assert_eq!((p(wide, "graph"), p(wide, "projector")), (p(two, "graph"), p(two, "projector")));
        assert!(p(shipped, "total") < p(wide, "total") && p(wide, "total") < p(two, "total"));
        let extra = p(wide, "total") - p(wide, "graph") - p(wide, "projector");
        assert!(extra > p(goal, "total") && extra < p(goal, "total") * 101 / 100, "{size}: {extra} vs {}", p(goal, "total"));
        // At half the width, the graph and the projector hold about a quarter of the weights;
        // the lift and the concepts' projection add under 2% to the rest.
        for k in ["graph", "projector"] {
            assert!(p(shipped, k) * 3 < p(wide, k), "{size} {k}");
        }
        let extra = p(shipped, "total") - p(shipped, "graph") - p(shipped, "projector");
        assert!(extra > p(goal, "total") && extra < p(goal, "total") * 102 / 100, "{size}: {extra} vs {}", p(goal, "total"));
        assert_eq!(shipped["prompt_width"].as_u64().unwrap() * 2, goal["prompt_width"].as_u64().unwrap());
        assert!(shipped["config"]["shared_layers"].as_u64().unwrap() > 0 && two["config"]["shared_layers"] == 0);
    }
    assert_eq!(rows.len(), 2 * (3 + 3 * 4), "goal, subs and stacked once, the four projector methods in three layouts, two sizes");
    assert_eq!(row("stacked", "small", "two-instances", false)["config"]["shared_layers"], 0, "stacked keeps its two backbones");
}

#[test]
fn model_convert_writes_a_smaller_file_that_loads_and_refuses_bad_requests() {
    let dir = std::env::temp_dir().join(format!("istar-convert-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    // The shipped files are in int8: widened to half precision, then back to int8 (the
    // default).
    let int8_shipped = concat!(env!("CARGO_MANIFEST_DIR"), "/../weights/istar-small.istar");
    let half = dir.join("istar-f16.istar");
    let out = istar(&["model", "convert", "--weights", int8_shipped, "--out", half.to_str().unwrap(), "--to", "f16"]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let shipped = half.to_str().unwrap();
    let int8 = dir.join("istar-int8.istar");
    let out = istar(&["model", "convert", "--weights", shipped, "--out", int8.to_str().unwrap()]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let (before, after) = (std::fs::metadata(shipped).unwrap().len(), std::fs::metadata(&int8).unwrap().len());
    assert!(after * 100 < before * 60, "int8 {after} bytes from {before}");
    assert!(String::from_utf8_lossy(&out.stdout).contains("int8-block32"));
    let cfg = istar_core::model::weights::read_config(&std::fs::read(&int8).unwrap()).unwrap();
    assert_eq!(cfg.method.name(), "istar");
    // Unknown precisions, a missing file and writing over the input are refused, and nothing
    // is written.
    for (args, says) in [
        (vec!["--weights", shipped, "--out", "/nonexistent-dir/x.istar", "--to", "f8"], "unknown precision"),
        (vec!["--weights", "/nonexistent.istar", "--out", dir.join("y.istar").to_str().unwrap(), "--to", "f16"], "nonexistent.istar"),
        (vec!["--weights", int8.to_str().unwrap(), "--out", int8.to_str().unwrap()], "write the converted file elsewhere"),
    ] {
        let out = istar(&[&["model", "convert"][..], &args].concat());
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{args:?}: {err}");
        assert!(err.contains(says), "{args:?}: {err}");
    }
    assert!(!dir.join("y.istar").exists());
    assert_eq!(std::fs::metadata(&int8).unwrap().len(), after, "the refused conversion left the file as it was");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn train_builds_the_layout_it_is_asked_for() {
    let dir = std::env::temp_dir().join(format!("istar-train-layout-{}", std::process::id()));
    let run = |layout: Option<&str>| {
        let out_dir = dir.join(layout.unwrap_or("default"));
        let mut args = vec!["train", "--method", "istar", "--size", "tiny", "--steps", "2", "--lanes", "2", "--demos", "1"];
        args.extend(["--variants", "place-lid-closed", "--checkpoint-every", "0", "--json", "--out", out_dir.to_str().unwrap()]);
        match layout {
            Some(l) => args.extend(["--layout", l, "--dagger", "0"]),
            // The default layout, with one short DAgger round after step 1.
            None => args.extend(["--dagger", "1", "--dagger-episodes", "1"]),
        }
        let out = istar(&args);
        assert!(out.status.success(), "{layout:?}: {}", String::from_utf8_lossy(&out.stderr));
        let v: serde_json::Value = serde_json::from_slice(&out.stdout).expect("one JSON document");
        let c = &v["runs"][0]["summary"]["config"];
        let rounds = v["runs"][0]["dagger"].as_array().unwrap();
        if layout.is_none() {
            assert_eq!(rounds.len(), 1, "{v}");
            assert_eq!(rounds[0]["after_step"], 1);
            assert_eq!(rounds[0]["episodes"], 1);
            assert!(out_dir.join("istar-tiny-s0/dagger-round1.json").exists(), "the round's rollouts are kept for a resume");
        } else {
            assert!(rounds.is_empty());
        }
        (c["shared_trunk"].as_bool().unwrap(), c["narrow_prompt"].as_bool().unwrap())
    };
    assert_eq!(run(None), (true, true), "the shipped layout by default");
    assert_eq!(run(Some("shared-wide")), (true, false));
    assert_eq!(run(Some("separate")), (false, false));
    let out = istar(&["train", "--layout", "wide", "--steps", "1", "--out", dir.to_str().unwrap()]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success() && err.contains("unknown layout 'wide'") && !err.contains("panicked"), "{err}");
    let _ = std::fs::remove_dir_all(dir);
}

/// A build without the `wgpu` feature (CI's, the default) says how to get the GPU backend,
/// before it records a demonstration or writes anything.
#[cfg(not(feature = "wgpu"))]
#[test]
fn train_on_wgpu_without_the_feature_says_how_to_build_it() {
    let dir = std::env::temp_dir().join(format!("istar-train-wgpu-{}", std::process::id()));
    let out = istar(&["train", "--size", "tiny", "--steps", "1", "--backend", "wgpu", "--out", dir.to_str().unwrap()]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert!(err.contains("--features wgpu") && !err.contains("panicked"), "{err}");
    assert!(!dir.exists(), "nothing is written");
    let out = istar(&["bench", "--methods", "goal", "--sizes", "tiny", "--no-sim", "--backend", "wgpu"]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success() && err.contains("--features wgpu") && !err.contains("panicked"), "{err}");
}

/// `istar ... | head`: the reader goes away before the output ends, and the command ends
/// quietly (by SIGPIPE, as command-line tools do) instead of panicking.
#[cfg(unix)]
#[test]
fn output_into_a_closed_pipe_ends_quietly() {
    use std::os::unix::process::ExitStatusExt;
    use std::process::Stdio;
    // More than a pipe holds (64 KiB), so the writes must meet the closed end.
    let mut child = Command::new(env!("CARGO_BIN_EXE_istar"))
        .args(["bench", "--describe", "--methods", "istar,goal,subs", "--sizes", "small,large"])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("istar runs");
    drop(child.stdout.take());
    let out = child.wait_with_output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!err.contains("panicked"), "{err}");
    assert_eq!(out.status.signal(), Some(13), "ended by SIGPIPE: {:?}", out.status);
}

#[test]
fn bench_refuses_unknown_methods_and_empty_runs() {
    for args in [
        vec!["bench", "--methods", "vima"],
        vec!["bench", "--sizes", "huge"],
        vec!["bench", "--layouts", "wide"],
        vec!["bench", "--runs", "0"],
        vec!["bench", "--train-lanes", "0"],
        vec!["bench", "--backend", "tpu"],
    ] {
        let out = istar(&args);
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(!out.status.success(), "{args:?}");
        assert!(err.starts_with("error: ") && !err.contains("panicked"), "{args:?}: {err}");
    }
}

/// `istar trace` plays one episode of the shipped goal-only weights beside the expert: one row
/// per query with both chunks' motions, the tool's pose, the needed subtask; a bad variant,
/// seed range or weight file is refused with a message.
#[test]
fn trace_shows_the_policy_beside_the_expert_at_every_query() {
    let weights = concat!(env!("CARGO_MANIFEST_DIR"), "/../weights/goal-small.istar");
    let out = istar(&["trace", "--weights", weights, "--variant", "open-lid", "--seed", "500000", "--json"]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).expect("one JSON document");
    let rows = v["rows"].as_array().unwrap();
    assert!(!rows.is_empty());
    assert_eq!(v["prompt"], "open the lid");
    for (i, r) in rows.iter().enumerate() {
        assert_eq!(r["query"].as_u64(), Some(i as u64));
        assert_eq!(r["policy"]["translation"].as_array().unwrap().len(), 3, "{r}");
        assert_eq!(r["expert"]["rotation"].as_array().unwrap().len(), 3, "{r}");
        assert!(r["error"].is_null(), "{r}");
    }
    assert!(v["error"].is_null());
    let ended = v["ended"].as_str().unwrap();
    assert!(["success", "horizon"].contains(&ended), "a learned policy ends on success or at the horizon: {ended}");
    assert_eq!(ended == "success", v["success"].as_bool().unwrap());
    // The first query: the tool at home (22 cm out, 22 cm up), holding nothing, and the expert's
    // first chunk reaching towards the lid.
    assert_eq!(rows[0]["needed"], "open the lid");
    assert!(rows[0]["held"].is_null());
    let moved: f64 = rows[0]["expert"]["translation"].as_array().unwrap().iter().map(|x| x.as_f64().unwrap().powi(2)).sum();
    assert!(moved.sqrt() > 0.02, "{}", rows[0]);
    let text = istar(&["trace", "--weights", weights, "--variant", "open-lid", "--seed", "500000"]);
    let text = String::from_utf8_lossy(&text.stdout);
    assert!(text.contains("(validation)") && text.contains("policy") && text.contains("expert"), "{text}");
    for args in [
        vec!["trace", "--weights", weights, "--variant", "juggle"],
        vec!["trace", "--weights", "/nonexistent.istar", "--variant", "stack"],
        vec!["trace", "--weights", weights, "--variant", "stack", "--execute", "0"],
    ] {
        let out = istar(&args);
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{args:?}: {err}");
        assert!(err.starts_with("error: ") && !err.contains("panicked"), "{args:?}: {err}");
    }
}

/// A report's rows can join runs evaluated before, on this machine or another, without playing
/// their episodes again: the same report as one command that played them all, and refusals of
/// a record played with other settings or given twice.
#[test]
fn eval_joins_recorded_runs_into_the_same_report() {
    let dir = std::env::temp_dir().join(format!("istar-recorded-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let weights = concat!(env!("CARGO_MANIFEST_DIR"), "/../weights/goal-small.istar");
    let common = ["--variant", "open-lid", "--episodes", "2", "--threads", "1", "--command", "test"];
    let path = |name: &str| dir.join(name).to_str().unwrap().to_string();
    let eval = |extra: &[&str], report: &str| {
        let mut args = vec!["eval"];
        args.extend(extra);
        args.extend(common);
        let report = path(report);
        args.extend(["--report", &report, "--json"]);
        let out = istar(&args);
        assert!(out.status.success(), "{args:?}: {}", String::from_utf8_lossy(&out.stderr));
        serde_json::from_slice::<serde_json::Value>(&out.stdout).expect("one JSON document")
    };
    let copy = path("goal-copy.istar");
    std::fs::copy(weights, &copy).unwrap();
    // Two files of one method: its two "seeds" (the same model twice, so both rows agree).
    let both = eval(&["--weights", &format!("goal={weights}"), &format!("goal={copy}")], "both");
    eval(&["--weights", &format!("goal={weights}")], "first");
    let joined = eval(&["--recorded", &path("first.json"), "--weights", &format!("goal={copy}")], "joined");
    assert_eq!(joined["reports"], both["reports"], "recorded and played runs make the same report");
    assert_eq!(joined["episodes"], both["episodes"]);
    assert_eq!(joined["weights"], both["weights"]);
    assert_eq!(std::fs::read_to_string(path("joined.md")).unwrap(), std::fs::read_to_string(path("both.md")).unwrap());
    let first = path("first.json");
    for (args, want) in [
        (vec!["eval", "--recorded", &first, "--variant", "open-lid", "--episodes", "3"], "episodes differs"),
        (vec!["eval", "--recorded", &first, "--variant", "stack", "--episodes", "2"], "variants differs"),
        (vec!["eval", "--recorded", &first, &first, "--variant", "open-lid", "--episodes", "2"], "twice"),
        (vec!["eval", "--recorded", &first, "--variant", "open-lid", "--episodes", "2", "--quantize", "int8"], "quantize differs"),
        (vec!["eval", "--weights", weights, "--variant", "open-lid", "--episodes", "2", "--quantize", "int4"], "int4"),
        (vec!["eval", "--recorded", &first, "--variant", "open-lid", "--episodes", "2", "--perception", "camera"], "perception differs"),
        (vec!["eval", "--weights", weights, "--variant", "open-lid", "--episodes", "2", "--perception", "0.01,0.1"], "three numbers"),
        (vec!["eval", "--weights", weights, "--variant", "open-lid", "--episodes", "2", "--perception", "0.5,0,0"], "jitter must be"),
        (vec!["eval", "--weights", weights, "--variant", "open-lid", "--episodes", "2", "--perception", "foggy"], "--perception foggy"),
        (vec!["eval", "--recorded", weights, "--variant", "open-lid", "--episodes", "2"], "not an `istar eval --report` JSON"),
        (vec!["eval", "--recorded", "/nonexistent.json"], "cannot read it"),
        // A suite model has no embeddings for the relational family's words.
        (vec!["eval", "--weights", weights, "--variant", "every-colour", "--episodes", "2"], "unknown word 'every'"),
    ] {
        let out = istar(&args);
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{args:?}: {err}");
        assert!(err.starts_with("error: ") && err.contains(want) && !err.contains("panicked"), "{args:?}: {err}");
    }
    let _ = std::fs::remove_dir_all(dir);
}
