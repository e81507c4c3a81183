//! Fast checks of the suite's data: names, seeds, splits and refusals (no physics).
use super::levels::{Level, Split};
use super::objects::{self as objs, seen_in_training};
use super::tasks::episodes;
use super::tasks::{VimaError, VimaInstance, VimaSpec, VimaTask};
use crate::prelude::*;
use crate::sim::object::{Colour, Shape};

fn instance(task: VimaTask, split: Split, seed: u64) -> VimaInstance {
    VimaInstance::new(&VimaSpec::new(task, split, seed)).unwrap_or_else(|e| panic!("{task} {split} seed {seed}: {e}"))
}

/// Every object an episode shows: the scene's and the prompt's own crops and scene images.
fn shown(i: &VimaInstance) -> Vec<(Shape, Colour)> {
    let mut v: Vec<(Shape, Colour)> = i.scene.objects.iter().map(|(d, _)| (d.shape, d.colour)).collect();
    v.extend(i.prompt.shown().map(|d| (d.shape, d.colour)));
    v
}

#[test]
fn task_names_are_vima_benchs_and_parse_back() {
    for t in VimaTask::ALL {
        assert_eq!(t.name().parse::<VimaTask>(), Ok(t));
    }
    // ALL is SEEN then HELD_OUT (lengths checked at compile time); no task is in both.
    assert!(VimaTask::SEEN.iter().all(|t| !VimaTask::HELD_OUT.contains(t)));
    let e = "sweep_without_exceeding".parse::<VimaTask>().unwrap_err();
    assert!(matches!(e, VimaError::UnknownTask(_)));
    assert!(e.to_string().contains("sweeping tasks are not implemented"), "{e}");
    assert!(matches!("L5".parse::<Split>(), Err(VimaError::UnknownLevel(_))));
    assert_eq!("l3".parse::<Split>(), Ok(Split::Eval(Level::L3)));
}

#[test]
fn the_same_seed_gives_the_same_episode() {
    for t in VimaTask::ALL {
        let split = if t.held_out() { Split::Eval(Level::L4) } else { Split::Train };
        let a = instance(t, split, 7);
        let b = instance(t, split, 7);
        let c = instance(t, split, 8);
        let json = |i: &VimaInstance| serde_json::to_string(&(&i.scene.objects, &i.prompt, &i.stages)).unwrap();
        assert_eq!(json(&a), json(&b), "{t}");
        assert_ne!(json(&a), json(&c), "{t}: seeds 7 and 8 gave the same scene");
        assert_eq!(a.horizon(), a.oracle_steps + 2);
    }
    let a = episodes(Split::Train, VimaTask::Rotate, 3, 5).unwrap();
    assert_eq!(a, episodes(Split::Train, VimaTask::Rotate, 3, 5).unwrap());
    let l1 = episodes(Split::Eval(Level::L1), VimaTask::Rotate, 3, 5).unwrap();
    assert!(a.iter().all(|s| l1.iter().all(|t| t.seed != s.seed)), "training and L1 share a seed");
}

#[test]
fn held_out_objects_and_templates_never_appear_in_training() {
    for t in VimaTask::ALL {
        assert!(episodes(Split::Train, t, 0, 1).is_ok() != t.held_out(), "{t}");
    }
    for t in VimaTask::SEEN {
        for spec in episodes(Split::Train, t, 11, 150).unwrap() {
            let i = VimaInstance::new(&spec).unwrap_or_else(|e| panic!("{t} seed {}: {e}", spec.seed));
            for (s, c) in shown(&i) {
                assert!(seen_in_training(s, c), "{t} seed {}: {c} {s} in training", spec.seed);
                assert!(!objs::NOVEL_DRAGGED.contains(&s) && !objs::NOVEL_BASES.contains(&s) && !objs::NOVEL_COLOURS.contains(&c));
                assert!(!objs::HELD_OUT_COMBINATIONS.contains(&(s, c)));
            }
        }
    }
}

#[test]
fn each_level_draws_what_it_holds_out() {
    for t in VimaTask::SEEN {
        for (k, spec) in episodes(Split::Eval(Level::L2), t, 5, 40).unwrap().iter().enumerate() {
            let i = VimaInstance::new(spec).unwrap_or_else(|e| panic!("{t} L2 #{k}: {e}"));
            let all = shown(&i);
            assert!(all.iter().any(|sc| objs::HELD_OUT_COMBINATIONS.contains(sc)), "{t} L2 #{k}: no held-out combination");
            assert!(all.iter().all(|(s, c)| !objs::NOVEL_COLOURS.contains(c) && !objs::NOVEL_DRAGGED.contains(s)));
        }
        for (k, spec) in episodes(Split::Eval(Level::L3), t, 5, 40).unwrap().iter().enumerate() {
            let i = VimaInstance::new(spec).unwrap_or_else(|e| panic!("{t} L3 #{k}: {e}"));
            let novel = |(s, c): &(Shape, Colour)| {
                objs::NOVEL_DRAGGED.contains(s) || objs::NOVEL_BASES.contains(s) || objs::NOVEL_COLOURS.contains(c)
            };
            assert!(shown(&i).iter().any(novel), "{t} L3 #{k}: no novel object");
        }
        for spec in episodes(Split::Eval(Level::L1), t, 5, 40).unwrap() {
            let i = VimaInstance::new(&spec).unwrap();
            assert!(shown(&i).iter().all(|(s, c)| seen_in_training(*s, *c)));
        }
    }
    for t in VimaTask::HELD_OUT {
        for spec in episodes(Split::Eval(Level::L4), t, 5, 40).unwrap() {
            let i = VimaInstance::new(&spec).unwrap();
            assert!(shown(&i).iter().all(|(s, c)| seen_in_training(*s, *c)), "{t}: L4 objects are seen ones");
        }
    }
}

#[test]
fn bad_specs_are_refused_with_a_message() {
    let e = VimaInstance::new(&VimaSpec::new(VimaTask::FollowMotion, Split::Train, 0)).unwrap_err();
    assert!(matches!(e, VimaError::NotInSplit { .. }));
    assert!(e.to_string().contains("held-out"), "{e}");
    let e = VimaInstance::new(&VimaSpec::new(VimaTask::Rotate, Split::Eval(Level::L4), 0)).unwrap_err();
    assert!(e.to_string().contains("L4"), "{e}");
    let mut s = VimaSpec::new(VimaTask::Rotate, Split::Train, 0);
    s.distractors = Some(9);
    let e = VimaInstance::new(&s).unwrap_err();
    assert!(matches!(e, VimaError::OutOfRange(_)) && e.to_string().contains("distractors"), "{e}");
    assert!(episodes(Split::Eval(Level::L4), VimaTask::Twist, 0, 3).is_err());
}

#[test]
fn prompts_interleave_words_with_images() {
    let i = instance(VimaTask::FollowOrder, Split::Train, 2);
    assert!(i.prompt.scenes.len() >= 2);
    assert_eq!(i.prompt.scenes.len(), i.stages.len());
    let i = instance(VimaTask::NovelNoun, Split::Train, 2);
    let words: Vec<&str> = i.prompt.words().collect();
    assert_eq!(words[..3], ["this", "is", "a"]);
    assert!(i.prompt.shown().count() == 2);
    let w = i.build().unwrap();
    let text = i.prompt.text(&w);
    assert!(text.starts_with("this is a ") && text.contains('['), "{text}");
    assert!(!i.prompt.to_prompt().parts.is_empty());
}

mod input {
    use super::instance;
    use crate::data::features::ModelSize;
    use crate::data::vocab::PromptError;
    use crate::model::{Method, PromptToken};
    use crate::prelude::*;
    use crate::robot::observation::Observation;
    use crate::sim::object::ObjectId;
    use crate::vima::input::*;
    use crate::vima::levels::{Level, Split};
    use crate::vima::primitive::{PickPlace, TablePose};
    use crate::vima::prompt::Part;
    use crate::vima::tasks::episodes;
    use crate::vima::tasks::{VimaInstance, VimaTask};
    use rand::{Rng, SeedableRng};

    #[test]
    fn every_prompt_of_every_level_encodes_within_the_models_limits() {
        let vocab = vima_vocab();
        let cfg = vima_config(Method::Istar, ModelSize::Small);
        for split in Split::ALL {
            for &task in split.tasks() {
                for spec in episodes(split, task, 3, 4).unwrap() {
                    let inst = instance(task, split, spec.seed);
                    let world = inst.build().unwrap();
                    let obs = Observation::of(&world);
                    let input = encode(&vocab, &inst.prompt, &obs).unwrap_or_else(|e| panic!("{task} {split}: {e}"));
                    assert!(input.objects.len() <= cfg.max_objects, "{task} {split}: {} object tokens", input.objects.len());
                    assert!(input.prompt.len() <= cfg.max_prompt_len, "{task} {split}: {} prompt tokens", input.prompt.len());
                    assert!(input.objects.iter().all(|f| f.len() == cfg.obj_feat_dim));
                    for t in &input.prompt {
                        if let PromptToken::Object(s) = t {
                            assert!(*s < input.objects.len());
                        }
                    }
                    // Each crop and each scene image's object is a token of its own, after the scene's.
                    let shown = inst.prompt.parts.iter().filter(|p| matches!(p, Part::Look(_))).count()
                        + inst.prompt.scenes.iter().map(|a| a.objects.len()).sum::<usize>();
                    assert_eq!(input.objects.len(), obs.overhead.len() + shown, "{task} {split}");
                    let subs = subtask_list(&vocab, &inst, &obs).unwrap_or_else(|| panic!("{task} {split}: no subtask list"));
                    assert!(!subs.is_empty());
                    crate::model::tensors::validate_batch(&cfg, &[input]).unwrap_or_else(|e| panic!("{task} {split}: {e}"));
                }
            }
        }
    }

    #[test]
    fn a_primitive_survives_its_bins_to_within_half_a_bin() {
        let cfg = vima_config(Method::Goal, ModelSize::Small);
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
        let (hx, hy) = ((X_BOUNDS.1 - X_BOUNDS.0) / cfg.x_bins as f32 / 2.0, (Y_BOUNDS.1 - Y_BOUNDS.0) / cfg.y_bins as f32 / 2.0);
        let hr = core::f32::consts::PI / cfg.rot_bins as f32;
        let turn_of = |p: &PickPlace| p.place.yaw - p.pick.yaw;
        let wrapped = |a: f32| libm::remainderf(a, 2.0 * core::f32::consts::PI).abs();
        for _ in 0..500 {
            let mut pose =
                || TablePose { x: rng.random_range(0.1..0.42), y: rng.random_range(-0.26..0.26), yaw: rng.random_range(-3.0..3.0) };
            let p = PickPlace { pick: pose(), place: pose() };
            let bins = primitive_bins(&cfg, &p);
            let q = primitive_of_bins(&cfg, &bins).unwrap();
            assert!((q.pick.x - p.pick.x).abs() <= hx + 1e-5 && (q.place.y - p.place.y).abs() <= hy + 1e-5, "{p:?} -> {q:?}");
            assert!(wrapped(q.pick.yaw - p.pick.yaw) <= hr + 1e-4, "{p:?} -> {q:?}");
            // The object turns by the same amount, within two half bins, and the wrist never more than half a turn.
            assert!(wrapped(turn_of(&q) - turn_of(&p)) <= 2.0 * hr + 1e-4, "{p:?} -> {q:?}");
            assert!(turn_of(&q).abs() <= core::f32::consts::PI);
        }
        // Off the table area: the nearest bin, never a panic.
        let far = PickPlace { pick: TablePose { x: 9.0, y: -9.0, yaw: f32::NAN }, place: TablePose { x: -1.0, y: 1.0, yaw: 99.0 } };
        let b = primitive_bins(&cfg, &far);
        assert_eq!(b[0] as usize, cfg.x_bins - 1);
        assert_eq!(b[1], 0);
        assert!(primitive_of_bins(&cfg, &b[..5]).is_none());
    }

    /// The pointer head's targets of the oracle's primitives decode back to them: the pick at
    /// the object under it, the place at the nearest scene or prompt-image object, each within
    /// half an offset bin, on every training task (the offsets' range holds every one of them).
    #[test]
    fn the_oracles_primitives_survive_the_pointer_targets() {
        let cfg = crate::vima::input::vima_config_with(Method::Istar, ModelSize::Small, crate::model::HeadKind::Pointer);
        let vocab = vima_vocab();
        let half = cfg.offset_range / cfg.offset_bins as f32 + 1e-5;
        let hr = core::f32::consts::PI / cfg.rot_bins as f32 + 1e-4;
        let wrapped = |a: f32| libm::remainderf(a, 2.0 * core::f32::consts::PI).abs();
        let (mut primitives, mut far) = (0, Vec::new());
        for task in VimaTask::SEEN {
            for spec in episodes(Split::Train, task, 3, 4).unwrap() {
                let ep = crate::vima::oracle_episode(&spec).unwrap();
                let inst = VimaInstance::new(&spec).unwrap();
                for step in &ep.steps {
                    let input = encode(&vocab, &inst.prompt, &step.observation).unwrap();
                    let parts =
                        crate::vima::input::pointer_targets(&cfg, &step.primitive, &input, step.observation.overhead.len()).unwrap();
                    assert!((parts[0] as usize) < step.observation.overhead.len(), "{task}: the pick points at a scene object");
                    let q = crate::vima::input::primitive_of_pointer(&cfg, &parts, &input).unwrap();
                    let p = step.primitive;
                    let off = [q.pick.x - p.pick.x, q.pick.y - p.pick.y, q.place.x - p.place.x, q.place.y - p.place.y];
                    if off.iter().any(|d| d.abs() > half) {
                        far.push(format!("{task} seed {}: {p:?} -> {q:?}", spec.seed));
                    }
                    assert!(wrapped(q.pick.yaw - p.pick.yaw) <= hr, "{task}: {p:?} -> {q:?}");
                    assert!(wrapped((q.place.yaw - q.pick.yaw) - (p.place.yaw - p.pick.yaw)) <= 2.0 * hr, "{task}: {p:?} -> {q:?}");
                    primitives += 1;
                }
            }
        }
        assert!(primitives > 40, "{primitives} primitives");
        assert!(far.is_empty(), "{} of {primitives} primitives lie beyond the offsets' range:\n{}", far.len(), far.join("\n"));
        // A crop has no position to point at.
        let inst = instance(VimaTask::VisualManipulation, Split::Eval(Level::L1), 1);
        let obs = Observation::of(&inst.build().unwrap());
        let input = encode(&vocab, &inst.prompt, &obs).unwrap();
        let crop = input.objects.iter().position(|f| crate::vima::input::token_xy(f).is_none());
        if let Some(c) = crop {
            let e = crate::vima::input::primitive_of_pointer(&cfg, &[c as u32, 0, 0, 0, 0, 0, 0, 0], &input).unwrap_err();
            assert!(e.contains("no position"), "{e}");
        }
        assert!(crate::vima::input::primitive_of_pointer(&cfg, &[0, 0, 0], &input).is_err());
    }

    #[test]
    fn a_prompt_with_an_unknown_word_or_object_is_refused() {
        let vocab = vima_vocab();
        let inst = instance(VimaTask::VisualManipulation, Split::Eval(Level::L1), 1);
        let obs = Observation::of(&inst.build().unwrap());
        let mut p = inst.prompt.clone();
        p.parts.push(Part::Word("teleport".into()));
        let e = encode(&vocab, &p, &obs).unwrap_err();
        assert!(matches!(e, PromptError::UnknownWord { ref word, .. } if word == "teleport"), "{e}");
        let mut p = inst.prompt.clone();
        p.parts.push(Part::Object(ObjectId(99)));
        assert!(matches!(encode(&vocab, &p, &obs), Err(PromptError::UnknownObject { .. })));
        let mut p = inst.prompt.clone();
        p.parts.push(Part::Scene(7));
        assert!(matches!(encode(&vocab, &p, &obs), Err(PromptError::UnknownObject { .. })));
        p.parts.clear();
        assert_eq!(encode(&vocab, &p, &obs), Err(PromptError::Empty));
    }
}
