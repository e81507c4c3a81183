//! What every fuzz target checks, shared by libFuzzer (`fuzz_targets/`, nightly, through
//! `bash scripts/fuzz.sh`) and the test suite's bounded smoke run (`tests/fuzz.rs`, stable).
//! Both include this file with `#[path]`, so the two run the same property.
//!
//! The property for every parser that reads from outside: no input panics, none allocates
//! more than 16 MB at once (libFuzzer's `-malloc_limit_mb`, the smoke run's allocator), and
//! what does not parse is refused with a message. Where an input does parse, the next step a
//! user's program takes with it runs too (a loaded model's configuration is valid, a typed
//! prompt's model input can be built, a parsed observation is answered by a policy).
#![allow(dead_code)]

use istar_core::agent::{EpisodePrompt, ModelPolicy};
use istar_core::data::features::{suite_config, ModelSize};
use istar_core::data::vocab::Vocab;
use istar_core::model::{weights, IstarModel, Method};
use istar_core::robot::observation::Observation;
use istar_core::rtde::codec::{ClientMessage, DataPackage, FieldType, Framer, Recipe, ServerMessage, TextMessage, PROTOCOL_VERSION};
use istar_core::rtde::virtual_ur3::{InProcess, VirtualConfig};
use istar_core::sim::tasks::{Task, TaskSpec, Variant};
use istar_core::vima::input::{encode as vima_encode, vima_vocab};
use istar_core::vima::levels::Split;
use istar_core::vima::prompt::{MultiPrompt, Slot};
use istar_core::vima::task::VimaTask;
use istar_core::vima::tasks::{VimaInstance, VimaSpec};
use std::sync::{Mutex, OnceLock};

/// One target's check: whether the input was accepted (parsed, loaded) or refused.
pub type Check = fn(&[u8]) -> bool;

/// Every target: its name (the file under `fuzz_targets/` and the folder under `fuzz/corpus/`)
/// and its check, which says whether the input was accepted (parsed, loaded) or refused.
pub const TARGETS: [(&str, Check); 6] = [
    ("rtde_decode", rtde_decode),
    ("weights", weight_file),
    ("prompt_text", prompt_text),
    ("observation_json", observation_json),
    ("ur3_server", ur3_server),
    ("vima_prompt", vima_prompt),
];

/// The largest single allocation any input may cause.
pub const MAX_ALLOCATION: usize = 16 << 20;

/// A refusal must say something.
fn refused(message: String) {
    assert!(!message.trim().is_empty(), "a refusal without a message");
}

/// The scene every prompt and observation target reads against: a Place scene with its lid
/// closed, from the validation range (seed 500,000).
struct Scene {
    vocab: Vocab,
    obs: Observation,
    prompt: String,
}

fn scene() -> &'static Scene {
    static SCENE: OnceLock<Scene> = OnceLock::new();
    SCENE.get_or_init(|| {
        let task = Task::new(&TaskSpec::new(Variant::PlaceLidClosed, 500_000)).expect("the scene builds");
        let world = task.build().expect("the scene builds");
        Scene { vocab: Vocab::suite(), obs: Observation::of(&world), prompt: task.prompt.text(&world) }
    })
}

// ---------------------------------------------------------------------------------------
// The RTDE decoder.

/// Arbitrary bytes into the RTDE decoder: it never allocates more than the bytes it was given
/// (every length it reads is bounded by the packet), and what decodes encodes back.
pub fn rtde_decode(data: &[u8]) -> bool {
    let accepted = ClientMessage::decode(data).is_ok();
    let _ = ServerMessage::decode(data);
    let mut f = Framer::new();
    for chunk in data.chunks(7) {
        f.push(chunk);
        while let Ok(Some((k, p))) = f.next_packet() {
            assert!(p.len() <= data.len());
            match ClientMessage::decode_payload(k, &p) {
                Ok(m) => {
                    let again = m.encode().unwrap();
                    assert_eq!(ClientMessage::decode(&again).unwrap().0, m);
                }
                Err(e) => refused(e.to_string()),
            }
            let _ = ServerMessage::decode_payload(k, &p);
        }
        assert!(f.pending() <= data.len());
    }
    let recipe = Recipe { id: 1, names: vec!["a".into(), "b".into()], types: vec![FieldType::Vector6d, FieldType::Bool] };
    let _ = recipe.unpack(&DataPackage { recipe_id: 1, payload: data.to_vec() });
    accepted
}

// ---------------------------------------------------------------------------------------
// The weight-file loader.

/// Arbitrary bytes as a weight file, as they come and with a valid checksum appended (so that
/// the configuration and the record behind it are reached): loaded or refused with a message.
pub fn weight_file(data: &[u8]) -> bool {
    let device = Default::default();
    let mut accepted = false;
    for bytes in [data.to_vec(), weights::seal(data.to_vec())] {
        match weights::from_bytes(&bytes, &device, None) {
            Ok(model) => {
                assert!(model.cfg.validate().is_ok(), "a loaded model has a valid configuration");
                accepted = true;
            }
            Err(e) => refused(e.to_string()),
        }
        match weights::read_config(&bytes) {
            Ok(cfg) => assert!(cfg.validate().is_ok()),
            Err(e) => refused(e.to_string()),
        }
    }
    accepted
}

/// A tiny model with the real-world suite's vocabulary and token layout (fast to query).
pub fn tiny_suite_model(method: Method) -> IstarModel {
    let cfg = suite_config(method, ModelSize::Small)
        .with_d_model(16)
        .with_n_heads(2)
        .with_d_ff(32)
        .with_prompt_dim(16)
        .with_graph_heads(2)
        .with_edge_hidden(8)
        .with_head_hidden(16);
    let cfg = if cfg.shared_layers > 0 { cfg.with_n_layers(2).with_shared_layers(1) } else { cfg.with_n_layers(1) };
    IstarModel::init(&cfg, &Default::default()).expect("the tiny configuration is valid")
}

// ---------------------------------------------------------------------------------------
// Prompts typed by people.

/// Any text (any UTF-8, any length) as a typed prompt against a scene: the words of the
/// vocabulary, or a refusal that names what is wrong; a prompt that parses gives the model
/// its input.
pub fn prompt_text(data: &[u8]) -> bool {
    let s = scene();
    let text = String::from_utf8_lossy(data);
    match s.vocab.parse(&text, &s.obs) {
        Ok(tokens) => assert!(!tokens.is_empty()),
        Err(e) => refused(e.to_string()),
    }
    match EpisodePrompt::of_text(&s.vocab, &text, &s.obs) {
        Ok(p) => {
            let input = p.step_input(&s.obs);
            assert!(!input.prompt.is_empty());
            let _ = p.candidate_tokens();
            true
        }
        Err(e) => {
            refused(e.to_string());
            false
        }
    }
}

// ---------------------------------------------------------------------------------------
// The camera port's observation JSON, as the UR3 client reads it.

fn observation_policy() -> &'static Mutex<ModelPolicy> {
    static POLICY: OnceLock<Mutex<ModelPolicy>> = OnceLock::new();
    POLICY.get_or_init(|| Mutex::new(ModelPolicy::new(tiny_suite_model(Method::Istar))))
}

/// An observation line from the camera port: parsed, or refused with a message; a parsed one
/// is answered by a policy (a tiny iSTAR model) with the scene's prompt, or refused.
pub fn observation_json(data: &[u8]) -> bool {
    let obs: Observation = match serde_json::from_slice(data) {
        Ok(o) => o,
        Err(e) => {
            refused(e.to_string());
            return false;
        }
    };
    let s = scene();
    let mut policy = observation_policy().lock().unwrap_or_else(|e| e.into_inner());
    match policy.begin_text(&s.prompt, &obs) {
        Ok(()) => match policy.next(&obs) {
            // A decided chunk is finite by construction (`ActionChunk::new` refuses others).
            Ok(_) => {}
            Err(e) => refused(e.to_string()),
        },
        Err(e) => refused(e.to_string()),
    }
    true
}

// ---------------------------------------------------------------------------------------
// The virtual UR3's request handling.

fn ur3() -> &'static Mutex<InProcess> {
    static UR3: OnceLock<Mutex<InProcess>> = OnceLock::new();
    UR3.get_or_init(|| {
        let cfg = VirtualConfig::ephemeral(TaskSpec::new(Variant::PlaceLidClosed, 500_000));
        Mutex::new(InProcess::new(cfg).expect("the virtual UR3 builds").without_physics())
    })
}

/// A byte stream into one RTDE connection of the virtual UR3 (in process, without physics; the
/// first byte picks the size of the pieces it arrives in, a controller cycle after each), then the rest
/// as camera request lines: every answer on RTDE is a well-formed server packet, every camera
/// answer one JSON line.
pub fn ur3_server(data: &[u8]) -> bool {
    let Some((&first, rest)) = data.split_first() else { return false };
    let piece = 1 + first as usize % 64;
    let ur3 = ur3().lock().unwrap_or_else(|e| e.into_inner());
    let answer = ur3.connection(rest, piece);
    let mut framer = Framer::new();
    framer.push(&answer);
    let mut answered = 0;
    while let Some((k, p)) = framer.next_packet().expect("the server's answer frames") {
        let m = ServerMessage::decode_payload(k, &p).expect("the server sends only packets it can decode");
        answered += usize::from(!matches!(m, ServerMessage::Text(_)));
    }
    assert_eq!(framer.pending(), 0, "the server's answer ends on a packet boundary");
    for line in String::from_utf8_lossy(rest).lines().take(4) {
        let a = ur3.camera(line);
        assert!(!a.contains('\n'), "one line per answer");
        serde_json::from_str::<serde_json::Value>(&a).expect("the camera answers JSON");
    }
    // Accepted: the server answered something other than a text message (a refusal).
    answered > 0
}

// ---------------------------------------------------------------------------------------
// VIMA-style prompts.

struct VimaScene {
    instance: VimaInstance,
    obs: Observation,
    vocab: Vocab,
}

fn vima_scene() -> &'static VimaScene {
    static SCENE: OnceLock<VimaScene> = OnceLock::new();
    SCENE.get_or_init(|| {
        let instance = VimaInstance::new(&VimaSpec::new(VimaTask::FollowOrder, Split::Train, 500_000)).expect("the VIMA scene builds");
        let world = instance.build().expect("the VIMA scene builds");
        VimaScene { obs: Observation::of(&world), instance, vocab: vima_vocab() }
    })
}

/// Arbitrary bytes as a multimodal prompt (its JSON form) and as a template whose `{k}` are
/// filled with the scene's objects and images: encoded for the model, or refused with a
/// message that says which word or reference is unknown.
pub fn vima_prompt(data: &[u8]) -> bool {
    let s = vima_scene();
    let mut accepted = false;
    if let Ok(p) = serde_json::from_slice::<MultiPrompt>(data) {
        match vima_encode(&s.vocab, &p, &s.obs) {
            Ok(input) => {
                assert!(input.prompt.len() >= p.parts.len());
                accepted = true;
            }
            Err(e) => refused(e.to_string()),
        }
    }
    let text = String::from_utf8_lossy(data);
    let mut slots: Vec<Slot> = Vec::new();
    slots.extend(s.obs.overhead.iter().map(|t| Slot::Object(istar_core::sim::object::ObjectId(t.slot))));
    slots.extend(s.instance.prompt.scenes.iter().cloned().map(Slot::Scene));
    let p = MultiPrompt::from_template(&text, &slots);
    match vima_encode(&s.vocab, &p, &s.obs) {
        Ok(input) => {
            assert!(input.objects.len() >= s.obs.overhead.len());
            accepted = true;
        }
        Err(e) => refused(e.to_string()),
    }
    accepted
}

// ---------------------------------------------------------------------------------------
// Seeds: well-formed inputs each target starts from (`tests/fuzz.rs` writes them into
// `fuzz/corpus/<target>/` with ISTAR_FUZZ_WRITE_SEEDS=1).

/// Well-formed inputs for `target`.
pub fn seeds(target: &str) -> Vec<Vec<u8>> {
    match target {
        "rtde_decode" | "ur3_server" => {
            let packets = rtde_session_packets();
            let all: Vec<u8> = packets.concat();
            let mut out: Vec<Vec<u8>> = packets;
            out.push(all);
            if target == "ur3_server" {
                for p in &mut out {
                    p.insert(0, 7);
                }
                out.push(b"\x01observation\ntask\nstatus\nnonsense\n".to_vec());
            }
            out
        }
        "weights" => {
            let model = tiny_suite_model(Method::Goal);
            let full = weights::to_bytes(&model).expect("a tiny model serialises");
            let half = weights::to_bytes_half(&model).expect("a tiny model serialises");
            let int8 = weights::to_bytes_as(&model, weights::Precision::Int8Block32).expect("a tiny model serialises");
            // The fuzz target appends the checksum itself: the seeds are bodies.
            vec![full[..full.len() - 8].to_vec(), half[..half.len() - 8].to_vec(), int8[..int8.len() - 8].to_vec()]
        }
        "prompt_text" => {
            let s = scene();
            let mut texts = vec![
                s.prompt.clone(),
                "open the lid".into(),
                "put the red block into the container".into(),
                "stack the blue block on the green block".into(),
                "pour the liquid from the cup into the container".into(),
                "open the lid and put them into the container and close the lid".into(),
            ];
            texts.push(format!("{} {}", s.prompt, s.prompt));
            texts.into_iter().map(String::into_bytes).collect()
        }
        "observation_json" => {
            let s = scene();
            let mut empty = s.obs.clone();
            empty.overhead.clear();
            empty.wrist.clear();
            vec![serde_json::to_vec(&s.obs).unwrap(), serde_json::to_vec(&empty).unwrap()]
        }
        "vima_prompt" => {
            let s = vima_scene();
            vec![
                serde_json::to_vec(&s.instance.prompt).unwrap(),
                b"rearrange to this {0} then restore".to_vec(),
                b"put {0} into {1} then {2} into {3}".to_vec(),
            ]
        }
        _ => Vec::new(),
    }
}

/// A client's session with the virtual UR3, packet by packet: negotiation, recipes, start,
/// inputs (the watchdog kicked, the servo command, joint targets), a text message and pause.
fn rtde_session_packets() -> Vec<Vec<u8>> {
    let inputs: Vec<String> = ["input_int_register_24", "input_int_register_25"]
        .into_iter()
        .map(String::from)
        .chain((24..31).map(|i| format!("input_double_register_{i}")))
        .collect();
    let mut payload = Vec::new();
    for v in [1i32, 1] {
        payload.extend_from_slice(&v.to_be_bytes());
    }
    let s = scene();
    for q in s.obs.joints.iter().map(|j| *j as f64).chain([0.0]) {
        payload.extend_from_slice(&q.to_be_bytes());
    }
    let messages = [
        ClientMessage::RequestProtocolVersion(PROTOCOL_VERSION),
        ClientMessage::GetControllerVersion,
        ClientMessage::SetupOutputs { frequency: 125.0, variables: vec!["actual_q".into(), "output_int_register_0".into()] },
        ClientMessage::SetupInputs { variables: inputs },
        ClientMessage::Start,
        ClientMessage::Data(DataPackage { recipe_id: 2, payload }),
        ClientMessage::Text(TextMessage::new(istar_core::rtde::codec::Level::Info, "fuzz", "hello")),
        ClientMessage::Pause,
    ];
    messages.iter().map(|m| m.encode().expect("a well-formed message encodes")).collect()
}
