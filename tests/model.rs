//! The model on the simulator's own data: demonstrations from the scripted expert,
//! encoded with the suite's vocabulary and features; weight files.
// burn slices take one range per dimension: `[i..i + 1]` slices the batch dimension.
#![allow(clippy::single_range_in_vec_init)]
use burn::optim::{AdamConfig, GradientsParams};
use burn::tensor::Device;
use istar_core::data::features::{chunk_target, encode, suite_config, ModelSize, MAX_OBJECTS, OBJ_FEAT_DIM, PROPRIO_DIM};
use istar_core::data::vocab::{PromptError, Vocab};
use istar_core::model::tensors::to_vec;
use istar_core::model::weights::{self, WeightsError};
use istar_core::model::{ActionTarget, IstarConfig, IstarModel, Method, PromptToken, StepExtras, StepInput, StepTarget};
use istar_core::robot::observation::Observation;
use istar_core::sim::episode::{run_episode, EpisodeConfig, ExpertPolicy};
use istar_core::sim::object::{Colour, Shape};
use istar_core::sim::prompt::Prompt;
use istar_core::sim::tasks::{Task, TaskSpec, Variant};

/// A small model on the suite's vocabulary and features.
fn small_cfg(method: Method) -> IstarConfig {
    IstarConfig::tiny(method)
        .with_vocab_size(Vocab::suite().len())
        .with_obj_feat_dim(OBJ_FEAT_DIM)
        .with_max_objects(MAX_OBJECTS)
        .with_proprio_dim(PROPRIO_DIM)
        .with_max_prompt_len(16)
        .with_subprompt_len(8)
        .with_d_model(48)
        .with_chunk_len(istar_core::robot::chunk::CHUNK_LEN)
        .with_action_dim(istar_core::robot::chunk::ACTION_DIM)
}

struct Sample {
    input: StepInput,
    target: StepTarget,
    /// Encoded candidate subprompts of the task, and which one is right.
    candidates: Vec<Vec<PromptToken>>,
    truth: usize,
    texts: Vec<String>,
}

/// Expert demonstrations of "put X into the container" with the lid closed and open.
fn demo_samples(vocab: &Vocab) -> Vec<Sample> {
    let mut out = Vec::new();
    for variant in [Variant::PlaceLidClosed, Variant::PlaceLidOpen] {
        let spec = TaskSpec::new(variant, 21);
        let task = Task::new(&spec).unwrap();
        let world = task.build().unwrap();
        // The task's subtask vocabulary: open the lid, put X into the container.
        let x = task.object.unwrap();
        let cands: Vec<Prompt> = vec![
            Prompt::from_template("open {0}", &[task.lid.unwrap()]),
            Prompt::from_template("put {0} into {1}", &[x, task.container.unwrap()]),
        ];
        let texts: Vec<String> = cands.iter().map(|p| p.text(&world)).collect();
        let mut policy = ExpertPolicy::new();
        let ep = run_episode(&spec, &mut policy, &EpisodeConfig::default(), &mut |_, _| {}).unwrap();
        assert!(ep.success);
        // Every third query: a handful of steps across both subtasks.
        for q in ep.queries.iter().step_by(3) {
            let obs: &Observation = &q.observation;
            let label = &q.labels.as_ref().unwrap()[0];
            let sub = vocab.encode(&label.subtask.prompt, obs).unwrap();
            let candidates: Vec<Vec<PromptToken>> = cands.iter().map(|p| vocab.encode(p, obs).unwrap()).collect();
            let truth = candidates.iter().position(|c| *c == sub).unwrap();
            let node = obs.overhead.iter().position(|t| t.slot == label.subtask.about.0).unwrap();
            let chunk = chunk_target(&q.actions);
            out.push(Sample {
                input: encode(vocab, &task.prompt, obs).unwrap(),
                target: StepTarget { action: ActionTarget::Chunk(chunk), subprompt: Some(sub), node: Some(node) },
                candidates,
                truth,
                texts: texts.clone(),
            });
        }
    }
    out
}

#[test]
fn istar_overfits_expert_demonstrations_and_names_the_next_subtask() {
    let vocab = Vocab::suite();
    let samples = demo_samples(&vocab);
    assert!(samples.len() >= 6, "a handful of demonstration steps: {}", samples.len());
    assert!(samples.iter().any(|s| s.truth == 0) && samples.iter().any(|s| s.truth == 1));
    // The subprompt term weighs as much as the action term here: the test asks whether the
    // network can name the subtask from the lid's pose, not how the default weights trade off.
    let cfg = small_cfg(Method::Istar).with_w_subprompt(1.0);
    let dev = Device::flex().autodiff();
    let mut model = IstarModel::init_seeded(&cfg, &dev, 3).unwrap();
    let batch: Vec<StepInput> = samples.iter().map(|s| s.input.clone()).collect();
    let targets: Vec<StepTarget> = samples.iter().map(|s| s.target.clone()).collect();
    let mut optim = AdamConfig::new().init();
    let (mut first, mut last, mut sub_last) = (None, 0.0, 0.0);
    for _ in 0..400 {
        let (_, losses) = model.forward_train(&batch, None, None, &targets).unwrap();
        last = losses.action.clone().into_scalar::<f32>();
        first.get_or_insert(last);
        sub_last = losses.subprompt.clone().map(|l| l.into_scalar::<f32>()).unwrap_or(0.0);
        let grads = GradientsParams::from_grads(losses.total.backward(), &model);
        model = optim.step(3e-3, model, grads);
    }
    let first = first.unwrap();
    eprintln!("action loss {first} -> {last}, subprompt loss -> {sub_last}");
    assert!(last < 0.4 * first, "action loss {first} -> {last}");
    let out = model.step(&batch, None, StepExtras::default()).unwrap();
    let sub = out.subprompt.as_ref().unwrap();
    for (i, s) in samples.iter().enumerate() {
        let read = model.read_back(&batch[i..i + 1], &sub.clone().slice([i..i + 1]), &s.candidates).unwrap();
        assert_eq!(read[0].0, s.truth, "step {i}: read back '{}' instead of '{}'", s.texts[read[0].0], s.texts[s.truth]);
    }
}

#[test]
fn batched_read_back_matches_one_sample_at_a_time_and_stages_run_in_order() {
    let vocab = Vocab::suite();
    // The lid-closed episode's queries: one candidate list for the whole batch.
    let all = demo_samples(&vocab);
    let texts = all[0].texts.clone();
    let samples: Vec<Sample> = all.into_iter().filter(|s| s.texts == texts).collect();
    assert!(samples.len() >= 3);
    let dev = Device::flex();
    let model = IstarModel::init_seeded(&small_cfg(Method::Istar), &dev, 11).unwrap();
    let batch: Vec<StepInput> = samples.iter().map(|s| s.input.clone()).collect();
    let mut stages = Vec::new();
    let out = model.step_traced(&batch, None, StepExtras::default(), &mut |s| stages.push(s)).unwrap();
    use istar_core::model::Stage::*;
    assert_eq!(stages, vec![Inputs, Prompt, Concepts, Graph, Projector, Policy, Head]);
    let sub = out.subprompt.unwrap();
    let cands = &samples[0].candidates;
    let all = model.read_back(&batch, &sub, cands).unwrap();
    for i in 0..batch.len() {
        let one = model.read_back(&batch[i..i + 1], &sub.clone().slice([i..i + 1]), cands).unwrap();
        assert_eq!(one[0].0, all[i].0, "sample {i}");
        assert!((one[0].1 - all[i].1).abs() < 1e-5, "sample {i}: {} vs {}", one[0].1, all[i].1);
    }
    let goal = IstarModel::init(&small_cfg(Method::Goal), &dev).unwrap();
    let mut stages = Vec::new();
    goal.step_traced(&batch, None, StepExtras::default(), &mut |s| stages.push(s)).unwrap();
    assert_eq!(stages, vec![Inputs, Prompt, Policy, Head], "the goal-only policy has no pre-action module");
}

/// The chunk a model predicts for one step input.
fn chunk_actions(model: &IstarModel, input: &StepInput) -> Vec<f32> {
    match model.step(std::slice::from_ref(input), None, StepExtras::default()).unwrap().action {
        istar_core::model::ActionPrediction::Chunk(x) => to_vec(x),
        _ => panic!("chunk head expected"),
    }
}

#[test]
fn weights_round_trip_and_bad_files_are_refused() {
    let dev = Device::flex();
    let cfg = small_cfg(Method::Istar);
    let model = IstarModel::init(&cfg, &dev).unwrap();
    let bytes = weights::to_bytes(&model).unwrap();
    let loaded = weights::from_bytes(&bytes, &dev, Some(&cfg)).unwrap();
    let vocab = Vocab::suite();
    let s = &demo_samples(&vocab)[0];
    let (va, vb) = (chunk_actions(&model, &s.input), chunk_actions(&loaded, &s.input));
    assert_eq!(va, vb, "loaded weights give the same actions");
    // Half precision (the shipped files): about half the size, loaded back as f32, and the
    // actions differ only by rounding.
    let half = weights::to_bytes_half(&model).unwrap();
    assert!(half.len() * 10 < bytes.len() * 6, "half {} vs full {} bytes", half.len(), bytes.len());
    let h = weights::from_bytes(&half, &dev, Some(&cfg)).unwrap();
    let vc = chunk_actions(&h, &s.input);
    let worst = va.iter().zip(&vc).map(|(x, y)| (x - y).abs()).fold(0.0f32, f32::max);
    assert!(worst < 1e-2 && worst > 0.0, "half-precision actions differ by {worst}");

    assert_eq!(weights::from_bytes(b"hello", &dev, None).unwrap_err(), WeightsError::BadMagic);
    let truncated = &bytes[..bytes.len() / 2];
    assert!(matches!(weights::from_bytes(truncated, &dev, None), Err(WeightsError::Truncated { .. })));
    let mut corrupted = bytes.clone();
    let mid = corrupted.len() / 2;
    corrupted[mid] ^= 0x55;
    assert_eq!(weights::from_bytes(&corrupted, &dev, None).unwrap_err(), WeightsError::Corrupted);
    let goal = small_cfg(Method::Goal);
    let e = weights::from_bytes(&bytes, &dev, Some(&goal)).unwrap_err();
    assert!(matches!(e, WeightsError::Mismatch { .. }));
    assert!(e.to_string().contains("different model"), "{e}");
}

#[test]
fn int8_weight_files_load_exactly_what_the_quantised_evaluation_measured() {
    let dev = Device::flex();
    let cfg = small_cfg(Method::Istar);
    let model = IstarModel::init(&cfg, &dev).unwrap();
    let half = weights::to_bytes_half(&model).unwrap();
    let int8 = weights::to_bytes_as(&model, weights::Precision::Int8Block32).unwrap();
    assert!(int8.len() * 100 < half.len() * 60, "int8 {} vs half {} bytes", int8.len(), half.len());
    assert_eq!(serde_json::to_value(weights::read_config(&int8).unwrap()).unwrap(), serde_json::to_value(&cfg).unwrap());
    let loaded = weights::from_bytes(&int8, &dev, Some(&cfg)).unwrap();
    // `istar eval --quantize int8-block32` plays this model: the file must load as it, bit for bit.
    let measured = weights::fake_quantize_int8_blocks(&model, weights::INT8_BLOCK);
    let vocab = Vocab::suite();
    let s = &demo_samples(&vocab)[0];
    let (a, b, full) = (chunk_actions(&loaded, &s.input), chunk_actions(&measured, &s.input), chunk_actions(&model, &s.input));
    assert_eq!(a, b, "the int8 file loads as the fake-quantised model");
    let worst = a.iter().zip(&full).map(|(x, y)| (x - y).abs()).fold(0.0f32, f32::max);
    assert!(worst > 0.0 && worst < 5e-2, "int8 actions differ from f32 by {worst}");
    // Written again in int8 it is the same file: its values are already on their blocks' steps.
    assert_eq!(weights::to_bytes_as(&loaded, weights::Precision::Int8Block32).unwrap(), int8);

    // Damaged files are refused with what is wrong, never loaded or panicked on.
    let n = int8.len();
    assert!(matches!(weights::from_bytes(&int8[..n / 2], &dev, None), Err(WeightsError::Corrupted | WeightsError::Truncated { .. })));
    let mut corrupted = int8.clone();
    corrupted[n / 2] ^= 0x55;
    assert_eq!(weights::from_bytes(&corrupted, &dev, None).unwrap_err(), WeightsError::Corrupted);
    let e = weights::from_bytes(&int8, &dev, Some(&small_cfg(Method::Goal))).unwrap_err();
    assert!(matches!(e, WeightsError::Mismatch { .. }), "{e}");
    // A sealed file with one tensor too few, or a dimension changed, does not fit the model.
    let body = &int8[..n - 8];
    let e = weights::from_bytes(&weights::seal(body[..body.len() - 40].to_vec()), &dev, None).unwrap_err();
    assert!(matches!(e, WeightsError::Truncated { .. } | WeightsError::Record(_)), "{e}");
    let cfg_len = u32::from_le_bytes(int8[8..12].try_into().unwrap()) as usize;
    let first_dim = 12 + cfg_len + 4 + 4 + 1;
    let mut reshaped = body.to_vec();
    reshaped[first_dim] ^= 1;
    let e = weights::from_bytes(&weights::seal(reshaped), &dev, None).unwrap_err();
    assert!(matches!(e, WeightsError::Truncated { .. } | WeightsError::Record(_)), "{e}");
    // Non-finite weights cannot be stored.
    let nan = burn::module::Module::map(model.clone(), &mut PoisonFirst(false));
    assert!(matches!(weights::to_bytes_as(&nan, weights::Precision::Int8Block32), Err(WeightsError::Record(_))));
}

/// Sets one element of the first float parameter to NaN.
struct PoisonFirst(bool);

impl burn::module::ModuleMapper for PoisonFirst {
    fn map_float<const D: usize>(
        &mut self,
        param: burn::module::Param<burn::tensor::Tensor<D>>,
    ) -> burn::module::Param<burn::tensor::Tensor<D>> {
        if std::mem::replace(&mut self.0, true) {
            return param;
        }
        param.map(|t| {
            let (shape, device) = (t.shape(), t.device());
            let mut v = to_vec(t);
            v[0] = f32::NAN;
            burn::tensor::Tensor::from_data(burn::tensor::TensorData::new(v, shape), &device)
        })
    }
}

#[test]
fn suite_sizes_match_the_paper() {
    let dev = Device::flex();
    let count = |m, s| IstarModel::init(&suite_config(m, s), &dev).unwrap().param_counts().total as f64;
    let goal_small = count(Method::Goal, ModelSize::Small);
    let goal_large = count(Method::Goal, ModelSize::Large);
    let istar_small = count(Method::Istar, ModelSize::Small);
    assert!((1.7e6..2.4e6).contains(&goal_small), "{goal_small}");
    assert!((3.5e6..5.0e6).contains(&goal_large), "{goal_large}");
    // iSTAR on the small backbone totals about the large goal-only model.
    assert!((istar_small / goal_large - 1.0).abs() < 0.1, "{istar_small} vs {goal_large}");
}

#[test]
fn prompts_with_unknown_words_are_reported_not_dropped() {
    let vocab = Vocab::suite();
    let task = Task::new(&TaskSpec::new(Variant::PlaceLidClosed, 4)).unwrap();
    let world = task.build().unwrap();
    let obs = Observation::of(&world);
    let text = task.prompt.text(&world);
    let parsed = vocab.parse(&text, &obs).unwrap();
    assert_eq!(parsed, vocab.encode(&task.prompt, &obs).unwrap(), "free text parses like the structured prompt");
    let x = world.body(task.object.unwrap()).unwrap().desc.name();
    assert_eq!(x.split(' ').count(), 3, "{x}");
    let e = vocab.parse(&format!("put {x} gingerly into the container"), &obs).unwrap_err();
    assert_eq!(e, PromptError::UnknownWord { word: "gingerly".into(), position: 4, suggestion: None });
    assert!(e.to_string().contains("'gingerly'"));
    let e = vocab.parse(&format!("put {x} into the contianer"), &obs).unwrap_err();
    assert_eq!(e, PromptError::UnknownWord { word: "contianer".into(), position: 6, suggestion: Some("container".into()) });
    assert!(e.to_string().contains("did you mean 'container'?"), "{e}");
    // A colour and shape of the suite that this scene does not hold names nothing: refused,
    // with the phrase and where it stands.
    let absent = Colour::ALL
        .iter()
        .flat_map(|c| [Shape::Cube, Shape::Brick, Shape::Cylinder].map(|s| (*c, s)))
        .find(|(c, s)| !obs.overhead.iter().any(|t| t.colour == *c && t.shape == *s))
        .expect("a scene holds a few objects, not every colour and shape");
    let phrase = format!("the {} {}", absent.0.adjective(), absent.1.noun());
    let e = vocab.parse(&format!("put {phrase} into the container"), &obs).unwrap_err();
    let PromptError::UnknownObject { phrase: said, position: 1, scene } = &e else { panic!("{e:?}") };
    assert_eq!(said, &phrase);
    // The message lists what the scene has, by the names the parser accepts.
    assert!(scene.contains(&"the container".to_string()) && scene.contains(&"the lid".to_string()), "{scene:?}");
    for name in scene.iter().filter(|n| n.split(' ').count() == 3) {
        assert!(vocab.parse(&format!("put {name} into the container"), &obs).is_ok(), "{name} is listed but not accepted");
    }
    // The same shape in a colour the scene has is found.
    let present = obs.overhead.iter().find(|t| matches!(t.shape, Shape::Cube | Shape::Brick | Shape::Cylinder)).expect("a block to place");
    let name = format!("put the {} {} into the container", present.colour.adjective(), present.shape.noun());
    assert!(vocab.parse(&name, &obs).is_ok(), "{name}");
    assert_eq!(vocab.parse("   ", &obs).unwrap_err(), PromptError::Empty);
}

/// A variant's own goal prompt as free text (how every policy is started: `Policy::reset`
/// takes the prompt, in the simulator, the page and on the UR3) gives the policy what the task
/// itself gives it: the same goal tokens, the same subtask list for `subs`, and the same
/// candidates for iSTAR's read-back. On scenes of every seed range the project uses
/// (demonstrations, DAgger, validation, test), so that no evaluation depends on the difference.
#[test]
fn a_variants_prompt_typed_as_text_starts_the_policy_as_the_task_does() {
    use istar_core::agent::EpisodePrompt;
    let vocab = Vocab::suite();
    let seeds = (0..60).chain(200_000..200_020).chain(500_000..500_030).chain(1_000_000..1_000_030);
    for seed in seeds {
        for v in Variant::ALL {
            let task = Task::new(&TaskSpec::new(v, seed)).unwrap();
            let world = task.build().unwrap();
            let obs = Observation::of(&world);
            let text = task.prompt.text(&world);
            let of_task = EpisodePrompt::of_task(&vocab, &task, &world).unwrap();
            let of_text = EpisodePrompt::of_text(&vocab, &text, &obs).unwrap();
            assert_eq!(of_text.goal, of_task.goal, "{v} seed {seed}: \"{text}\"");
            assert_eq!(of_text.subtasks, of_task.subtasks, "{v} seed {seed}: \"{text}\": subtask list");
            // In the same order: the read-back reports a candidate by its index.
            assert_eq!(of_text.candidates, of_task.candidates, "{v} seed {seed}: \"{text}\": read-back candidates");
        }
    }
}
