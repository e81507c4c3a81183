//! The page's episode in wasm (run under Node by `wasm-bindgen-test-runner`; `scripts/test.sh`):
//! the order in which the page drives `sim::episode::Runner` through the `Episode` API, and its
//! busy state. Nothing runs before a query; a query queues its whole chunk (125 control
//! ticks); a second query while the chunk runs is refused; ticks run the chunk and no further;
//! run-to-end gives the episode that `run_episode` records natively for the same seed.
#![cfg(target_arch = "wasm32")]
use istar_core::sim::episode::{run_episode, EpisodeConfig, ExpertPolicy};
use istar_core::sim::tasks::{TaskSpec, Variant};
use istar_web::Episode;
use serde::Serialize;
use serde_json::{json, Value};
use wasm_bindgen::JsValue;
use wasm_bindgen_futures::JsFuture;
use wasm_bindgen_test::wasm_bindgen_test;

fn js(v: Value) -> JsValue {
    v.serialize(&serde_wasm_bindgen::Serializer::json_compatible()).unwrap()
}

fn rust(v: JsValue) -> Value {
    serde_wasm_bindgen::from_value(v).unwrap()
}

fn message(e: JsValue) -> String {
    js_sys::Error::from(e).message().into()
}

#[wasm_bindgen_test]
async fn the_page_queries_then_runs_each_chunk_tick_by_tick_and_ends_as_natively() {
    let seed = 500_000;
    let ep = Episode::new(js(json!({"variant": "place-lid-closed", "seed": seed, "method": "expert"}))).unwrap();
    assert!(ep.needs_query() && ep.pending_ticks() == 0 && ep.phase() == "acting");
    let start = rust(ep.frame().unwrap());
    // Nothing runs before the first query.
    assert_eq!(rust(ep.tick(10).unwrap()), start, "ticks before the query run nothing");
    let report = rust(JsFuture::from(ep.query()).await.unwrap());
    assert_eq!((report["query"].as_u64(), report["ended"].as_bool()), (Some(0), Some(false)), "{report}");
    assert_eq!(report["actions"].as_array().map(Vec::len), Some(25));
    assert_eq!(ep.pending_ticks(), 125, "the whole chunk at 125 Hz");
    assert!(!ep.needs_query());
    // One query at a time: the chunk must run first.
    let refused = message(JsFuture::from(ep.query()).await.unwrap_err());
    assert!(refused.contains("still running"), "{refused}");
    ep.tick(100).unwrap();
    assert_eq!(ep.pending_ticks(), 25);
    ep.tick(1000).unwrap();
    assert!(ep.pending_ticks() == 0 && ep.needs_query(), "ticks stop at the chunk's end, for the next query");
    // Run to the end: the same episode as the native loop's.
    let summary = rust(JsFuture::from(ep.run()).await.unwrap());
    let native =
        run_episode(&TaskSpec::new(Variant::PlaceLidClosed, seed), &mut ExpertPolicy::new(), &EpisodeConfig::default(), &mut |_, _| {})
            .unwrap();
    assert_eq!(summary["success"].as_bool(), Some(native.success));
    assert_eq!(summary["chunks"].as_u64(), Some(native.queries.len() as u64));
    assert_eq!(summary["ticks"].as_u64(), Some(native.ticks));
    assert_eq!(summary["ended"].as_str(), Some("done"));
    assert!(ep.done() && !ep.needs_query());
    let after = message(JsFuture::from(ep.query()).await.unwrap_err());
    assert!(after.contains("has ended"), "{after}");
}

#[wasm_bindgen_test]
fn the_page_refuses_what_it_cannot_play_before_an_episode_exists() {
    let unknown =
        Episode::new(js(json!({"variant": "place-lid-closed", "seed": 1, "method": "expert", "prompt": "fly the cube to the moon"})));
    let e = message(unknown.err().map(JsValue::from).unwrap());
    assert!(e.contains("fly"), "the unknown word is named: {e}");
    let no_model = Episode::new(js(json!({"variant": "place-lid-closed", "seed": 1, "method": "istar"})));
    let e = message(no_model.err().map(JsValue::from).unwrap());
    assert!(e.contains("no model 'istar' is loaded"), "{e}");
}
