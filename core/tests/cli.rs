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
        "bench", "--methods", "goal,istar", "--sizes", "tiny", "--queries", "4", "--warmup", "1", "--runs", "1",
        "--batch", "3", "--batch-reps", "1", "--train-batch", "2", "--train-steps", "1", "--no-sim", "--json",
    ]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).expect("stdout is exactly one JSON document");
    assert_eq!(v["threads"], 1);
    let models = v["models"].as_array().unwrap();
    assert_eq!(models.len(), 3, "goal, and iSTAR on the shared trunk and as two instances");
    let (goal, istar, two) = (&models[0], &models[1], &models[2]);
    assert_eq!(goal["method"], "goal");
    assert_eq!((istar["layout"].as_str(), two["layout"].as_str()), (Some("shared-trunk"), Some("two-instances")));
    // The backbone-alone figure needs a whole policy backbone, which the shared trunk splits.
    assert!(istar["policy_backbone_object_tokens"].is_null());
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
    assert_eq!(v["targets"][0]["layout"], "shared-trunk");
    let ratio = v["targets"][0]["istar_over_goal"].as_f64().unwrap();
    assert!((ratio - p50 / goal["query_batch1"]["p50_ms"].as_f64().unwrap()).abs() < 1e-9);
}

#[test]
fn bench_describe_lists_every_parameter_tensor() {
    let out = istar(&["bench", "--describe", "--methods", "istar,goal", "--sizes", "small"]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).expect("one JSON document");
    let models = v["models"].as_array().unwrap();
    assert_eq!(models.len(), 3, "iSTAR on the shared trunk and as two instances, and goal");
    for m in models {
        let tensors = m["tensors"].as_array().unwrap();
        let elements: u64 = tensors.iter().map(|t| t["shape"].as_array().unwrap().iter().map(|d| d.as_u64().unwrap()).product::<u64>()).sum();
        assert_eq!(elements, m["params"]["total"].as_u64().unwrap(), "{}: the tensors are the whole model", m["method"]);
        assert!(tensors.iter().all(|t| !t["path"].as_str().unwrap().is_empty() && !t["module"].as_str().unwrap().is_empty()));
    }
    let (istar, two, goal) = (&models[0], &models[1], &models[2]);
    assert_eq!((istar["layout"].as_str(), two["layout"].as_str(), goal["layout"].as_str()), (Some("shared-trunk"), Some("two-instances"), Some("one-instance")));
    let c = &istar["config"];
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
    assert!(params(goal) < params(istar) && params(istar) < params(two));
    let paths: Vec<&str> = istar["tensors"].as_array().unwrap().iter().map(|t| t["path"].as_str().unwrap()).collect();
    assert!(paths.iter().any(|p| p.starts_with("graph.gru.")), "{paths:?}");
}

#[test]
fn model_info_counts_parameters_in_both_backbone_layouts() {
    let out = istar(&["model", "info", "--json"]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).expect("one JSON document");
    let rows = v["models"].as_array().unwrap();
    let row = |m: &str, s: &str, l: &str| rows.iter().find(|r| r["method"] == m && r["size"] == s && r["layout"] == l).unwrap_or_else(|| panic!("no {m} {s} {l}"));
    for size in ["small", "large"] {
        let (goal, shared, two) = (row("goal", size, "one-instance"), row("istar", size, "shared-trunk"), row("istar", size, "two-instances"));
        let p = |r: &serde_json::Value, k: &str| r["params"][k].as_u64().unwrap();
        // Both iSTARs have the same graph and projector; the shared trunk has no second
        // backbone, so beside them it is about the goal-only policy's size.
        assert_eq!((p(shared, "graph"), p(shared, "projector")), (p(two, "graph"), p(two, "projector")));
        assert!(p(shared, "total") < p(two, "total"));
        let extra = p(shared, "total") - p(shared, "graph") - p(shared, "projector");
        assert!(extra > p(goal, "total") && extra < p(goal, "total") * 101 / 100, "{size}: {extra} vs {}", p(goal, "total"));
        assert!(shared["config"]["shared_layers"].as_u64().unwrap() > 0 && two["config"]["shared_layers"] == 0);
    }
    assert_eq!(rows.len(), 2 * (3 + 2 * 4), "goal, subs and stacked once, the four projector methods in both layouts, two sizes");
    assert_eq!(row("stacked", "small", "two-instances")["config"]["shared_layers"], 0, "stacked keeps its two backbones");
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
    for args in [vec!["bench", "--methods", "vima"], vec!["bench", "--sizes", "huge"], vec!["bench", "--layouts", "wide"], vec!["bench", "--runs", "0"]] {
        let out = istar(&args);
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(!out.status.success(), "{args:?}");
        assert!(err.starts_with("error: ") && !err.contains("panicked"), "{args:?}: {err}");
    }
}
