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
