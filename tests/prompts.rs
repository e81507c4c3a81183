//! Prompts as people type them (`istar_core::data::lexicon`): paraphrases of every variant's
//! goal start the policy exactly as the variant's own prompt does (the same goal tokens, the same
//! subtask list for `subs`, the same read-back candidates for iSTAR), and prompts the models
//! cannot follow are refused with a message that says why.
use istar_core::agent::EpisodePrompt;
use istar_core::data::vocab::{PromptError, Vocab};
use istar_core::robot::observation::Observation;
use istar_core::sim::object::{object_name, Colour, Shape};
use istar_core::sim::tasks::{Task, TaskSpec, Variant};
use istar_core::sim::world::World;
use std::collections::BTreeMap;

/// Placeholders: `{x}` the object moved (the source cup of a pour), `{y}` what it goes on or
/// into, `{c}` the container, `{l}` the lid, as the scene names them ("the red cube"). Suffixes:
/// `n` without the article ("red cube"), `a` with "a", `b` as a block ("the red block") and `t`
/// as a thing ("the red object") where that names one object of the scene, `g` by another noun
/// ("the red mug", "the box"); `X`, `Y` in capitals.
const OPEN: &[&str] = &[
    "open the lid",
    "Open the lid.",
    "OPEN THE LID!",
    "please open the lid",
    "open the container",
    "open the box",
    "open the bin",
    "Open the box, please.",
    "remove the lid",
    "take off the lid",
    "take the lid off",
    "lift the lid",
    "uncover the container",
    "uncover the box",
    "open up the box",
    "open up the lid",
    "can you open the lid?",
    "could you please open the container",
    "now open the lid",
    "open a lid",
    "open this box",
    "open that container",
    "just open the lid",
    "open lid",
    "open box",
    "remove the box's lid",
    "take the container's lid off",
    "open the container lid",
    "open the box lid",
    "open the lid, please",
    "first, open the lid",
    "carefully remove the lid",
];

const CLOSE: &[&str] = &[
    "close the lid",
    "Close the lid.",
    "shut the lid",
    "shut the box",
    "close the container",
    "close the box",
    "close the bin",
    "cover the container",
    "cover the box",
    "put the lid on the container",
    "put the lid on the box",
    "put the lid on",
    "place the lid on the container",
    "set the lid on the box",
    "please close the lid",
    "close the lid please",
    "can you close the box?",
    "could you shut the container",
    "now close the lid",
    "close lid",
    "close box",
    "close the container's lid",
    "close the box lid",
    "put the lid back on the box",
    "shut the bin",
    "cover the bin",
    "close a lid",
    "close this box",
    "just close the lid",
    "gently close the lid",
    "place the lid onto the container",
    "put the lid on top of the box",
    "carefully shut the lid",
];

const STACK: &[&str] = &[
    "stack {x} on {y}",
    "Stack {x} on {y}.",
    "stack {x} onto {y}",
    "stack {x} on top of {y}",
    "put {x} on {y}",
    "put {x} onto {y}",
    "put {x} on top of {y}",
    "place {x} on {y}",
    "place {x} onto {y}",
    "place {x} on top of {y}",
    "set {x} on {y}",
    "move {x} onto {y}",
    "drop {x} on {y}",
    "pile {x} on {y}",
    "please stack {x} on {y}",
    "can you put {x} on top of {y}?",
    "carefully place {x} on {y}",
    "stack {xa} on {ya}",
    "put {xb} on {yb}",
    "stack {xt} on {yt}",
    "STACK {X} ON {Y}",
    "stack {x} atop {y}",
    "put {x} upon {y}",
    "gently put {x} on {y}",
    "now stack {x} on top of {y}",
    "stack {xn} on {yn}",
    "put {xn} on {yn}",
    "place {xb} on top of {yb}",
    "move {x} on top of {y}",
    "set {x} onto {y}",
    "put {x} atop {y}",
];

const POUR: &[&str] = &[
    "pour the liquid from {x} into {y}",
    "pour {x} into {y}",
    "pour {x} in {y}",
    "pour the water from {x} into {y}",
    "pour the water in {x} into {y}",
    "pour the contents of {x} into {y}",
    "pour {x}'s contents into {y}",
    "empty {x} into {y}",
    "empty {x} in {y}",
    "empty the liquid from {x} into {y}",
    "pour from {x} into {y}",
    "pour out {x} into {y}",
    "pour the liquid in {x} into {y}",
    "pour the liquid of {x} into {y}",
    "please pour {x} into {y}",
    "Pour {X} into {Y}.",
    "pour the water from {x} to {y}",
    "pour {x} to {y}",
    "empty {x}'s water into {y}",
    "pour {xn} into {yn}",
    "pour {xg} into {yg}",
    "pour the water from {xg} into {yg}",
    "carefully pour {x} into {y}",
    "can you pour the water from {x} into {y}?",
    "pour the drink from {x} into {y}",
    "empty the contents of {x} into {y}",
    "pour {x} into {y}, please",
    "pour the liquid out of {x} into {y}",
    "now pour the water from {x} into {y}",
    "pour the water of {xg} into {y}",
    "slowly empty {xg} in {yg}",
];

const PLACE: &[&str] = &[
    "put {x} into {c}",
    "put {x} in {c}",
    "put {x} inside {c}",
    "place {x} into {c}",
    "place {x} in {c}",
    "move {x} into {c}",
    "move {x} to {c}",
    "drop {x} into {c}",
    "drop {x} in {c}",
    "insert {x} into {c}",
    "put {x} in the box",
    "place {x} in the bin",
    "put {xb} in {c}",
    "put {xa} into {c}",
    "put {xn} in box",
    "Put {X} in the box.",
    "please put {x} into {c}",
    "can you place {x} inside the box?",
    "carefully put {x} in {c}",
    "transfer {x} into {c}",
    "set {x} in the box",
    "bring {x} to {c}",
    "put {x} into the basket",
    "place {xb} inside the bin",
    "move {xt} into the box",
    "put {x} inside of {c}",
    "drop {x} inside the container",
    "put {x} in to {c}",
    "now put {x} into {c}",
    "just place {x} in {c}",
    "put {x} into the crate",
];

const PLACE_AND_CLOSE: &[&str] = &[
    "put {x} into {c} and close {l}",
    "put {x} in {c} and close the lid",
    "place {x} in the box and shut the lid",
    "put {x} into {c}, then close the lid",
    "put {x} in the box, then close it",
    "put {x} in {c} and close it",
    "place {x} inside {c} and close the container",
    "put {x} in the bin and cover it",
    "move {x} into {c} and then close the lid",
    "drop {x} in the box and shut it",
    "put {x} into {c} and put the lid on",
    "put {x} into {c}, close the lid",
    "Put {X} in the box. Close the lid.",
    "please put {x} in {c} and close the lid",
    "place {xb} in {c} and close the box",
    "insert {x} into {c} then shut the lid",
    "put {x} in {c} then close the box",
    "put {x} into the basket and close it",
    "place {x} in {c} and put the lid on the container",
    "put {x} in {c} and then put the lid back on",
    "move {x} to {c} and close {l}",
    "put {xn} in box and close lid",
    "put {x} inside the box and cover the box",
    "drop {x} into the bin, then close the bin",
    "can you put {x} in the box and close the lid?",
    "carefully place {x} into {c} and shut the box",
    "put {x} into {c} and close the container's lid",
    "put {x} into {c} and close the box lid",
    "place {x} in the crate and then shut it",
    "transfer {x} into {c} and close it",
];

const STACK_PLACE: &[&str] = &[
    "stack {x} on {y} and put them into {c}",
    "stack {x} on {y} and put them in {c}",
    "stack {x} onto {y} and put both into the box",
    "put {x} on {y}, then put the stack in {c}",
    "put {x} on top of {y} and put them in the box",
    "stack {x} on {y}, then place the stack into {c}",
    "place {x} on {y} and move them into {c}",
    "stack {x} on {y} and put it into {c}",
    "stack {x} on {y} and then put them both in the bin",
    "stack {x} on top of {y} and place both of them inside {c}",
    "pile {x} on {y} and put the pile into {c}",
    "stack {x} on {y} and drop the tower in the box",
    "Stack {X} on {Y}. Put them in the box.",
    "please stack {x} on {y} and put them into {c}",
    "stack {xb} on {yb} and put them in {c}",
    "put {xn} on {yn} and put them into box",
    "stack {x} onto {y} then move them to {c}",
    "set {x} on {y} and put them in the basket",
    "stack {x} on {y}, put them into {c}",
    "can you stack {x} on {y} and put them into the box?",
    "stack {x} on {y} and transfer them to {c}",
    "place {x} onto {y} and then put the stack inside the box",
    "stack {x} atop {y} and put it into the bin",
    "put {x} upon {y} and place them in {c}",
    "carefully stack {x} on {y} and put both in {c}",
    "stack {x} on {y} and insert them into {c}",
    "move {x} on top of {y}, then put them into the crate",
    "stack {xa} on {ya} and put them in a box",
    "stack {x} on {y} and bring them to {c}",
    "put {x} on {y} and then put it in {c}",
];

fn paraphrases(v: Variant) -> &'static [&'static str] {
    match v {
        Variant::OpenLid => OPEN,
        Variant::CloseLid => CLOSE,
        Variant::Stack => STACK,
        Variant::PourCupToCup | Variant::PourCupToContainer => POUR,
        Variant::PlaceLidClosed | Variant::PlaceLidOpen => PLACE,
        Variant::PlaceAndClose => PLACE_AND_CLOSE,
        Variant::StackPlaceLidClosed | Variant::StackPlaceLidOpen => STACK_PLACE,
        // Not part of the suite: its prompts are checked in `horizon_prompts_read_as_typed`.
        v => panic!("{v} has no paraphrase list"),
    }
}

/// `the <colour> <noun>` if that names exactly one object of the scene, else the object's name.
fn by_noun(obs: &Observation, shape: Shape, colour: Colour, noun: &str, fits: impl Fn(Shape) -> bool) -> String {
    let n = obs.overhead.iter().filter(|t| fits(t.shape) && t.colour == colour).count();
    if n == 1 && fits(shape) {
        format!("the {} {noun}", colour.adjective())
    } else {
        object_name(shape, colour)
    }
}

/// The placeholders' texts for one scene.
fn names(task: &Task, world: &World, obs: &Observation) -> BTreeMap<String, String> {
    let mut out = BTreeMap::new();
    for (key, id) in [("x", task.object), ("y", task.target), ("c", task.container), ("l", task.lid)] {
        let Some(desc) = id.and_then(|id| world.body(id)).map(|b| b.desc.clone()) else { continue };
        let (shape, colour) = (desc.shape, desc.colour);
        let name = object_name(shape, colour);
        let bare = name.trim_start_matches("the ").to_string();
        out.insert(format!("{{{}}}", key.to_uppercase()), name.to_uppercase());
        out.insert(format!("{{{key}n}}"), bare.clone());
        out.insert(format!("{{{key}a}}"), format!("a {bare}"));
        out.insert(format!("{{{key}b}}"), by_noun(obs, shape, colour, "block", |s| matches!(s, Shape::Cube | Shape::Brick)));
        out.insert(format!("{{{key}t}}"), by_noun(obs, shape, colour, "object", Shape::graspable));
        let other = match shape {
            Shape::Cup => format!("the {} mug", colour.adjective()),
            Shape::Container => "the box".to_string(),
            _ => name.clone(),
        };
        out.insert(format!("{{{key}g}}"), other);
        out.insert(format!("{{{key}}}"), name);
    }
    out
}

fn fill(template: &str, names: &BTreeMap<String, String>) -> String {
    // Longest keys first, so that `{xn}` is not read as `{x}` followed by "n}".
    let mut keys: Vec<&String> = names.keys().collect();
    keys.sort_by_key(|k| std::cmp::Reverse(k.len()));
    let mut out = template.to_string();
    for k in keys {
        out = out.replace(k.as_str(), &names[k]);
    }
    assert!(!out.contains('{'), "a placeholder this variant has not: {template} -> {out}");
    out
}

#[test]
fn paraphrases_of_every_goal_start_the_policy_as_the_variants_own_prompt() {
    let vocab = Vocab::suite();
    let mut checked = 0;
    for v in Variant::ALL {
        let list = paraphrases(v);
        let distinct: std::collections::BTreeSet<&&str> = list.iter().collect();
        assert!(distinct.len() >= 30, "{v}: {} paraphrases", distinct.len());
        for seed in [500_000, 500_001, 500_002] {
            let task = Task::new(&TaskSpec::new(v, seed)).unwrap();
            let world = task.build().unwrap();
            let obs = Observation::of(&world);
            let own = EpisodePrompt::of_task(&vocab, &task, &world).unwrap();
            let names = names(&task, &world, &obs);
            for template in list {
                let text = fill(template, &names);
                let typed = EpisodePrompt::of_text(&vocab, &text, &obs).unwrap_or_else(|e| panic!("{v} seed {seed}: \"{text}\": {e}"));
                assert_eq!(typed.goal, own.goal, "{v} seed {seed}: \"{text}\"");
                assert_eq!(typed.subtasks, own.subtasks, "{v} seed {seed}: \"{text}\": subtask list");
                assert_eq!(typed.candidates, own.candidates, "{v} seed {seed}: \"{text}\": read-back candidates");
                checked += 1;
            }
        }
    }
    assert!(checked >= 900, "{checked}");
}

fn scene(v: Variant, seed: u64) -> (Task, World, Observation) {
    let task = Task::new(&TaskSpec::new(v, seed)).unwrap();
    let world = task.build().unwrap();
    let obs = Observation::of(&world);
    (task, world, obs)
}

#[test]
fn prompts_the_models_cannot_follow_are_refused_with_the_reason() {
    let vocab = Vocab::suite();
    let (task, world, obs) = scene(Variant::PlaceLidClosed, 500_000);
    let x = world.body(task.object.unwrap()).unwrap().desc.name();
    let err = |text: &str| vocab.parse(text, &obs).expect_err(text);
    let unknown = |text: &str, word: &str, position: usize, suggestion: Option<&str>| {
        let e = err(text);
        assert_eq!(e, PromptError::UnknownWord { word: word.into(), position, suggestion: suggestion.map(String::from) }, "{text}");
        let msg = e.to_string();
        assert!(msg.contains(&format!("'{word}' at position {}", position + 1)), "{msg}");
        if let Some(s) = suggestion {
            assert!(msg.contains(&format!("did you mean '{s}'")), "{msg}");
        }
    };
    unknown(&format!("teleport {x} into the box"), "teleport", 0, None);
    unknown(&format!("put {x} into the contianer"), "contianer", 6, Some("container"));
    unknown(&format!("put teh {} into the box", x.trim_start_matches("the ")), "teh", 1, Some("the"));
    unknown(&format!("put {x} into the box quickly"), "quickly", 7, None);
    unknown("open the fridge", "fridge", 2, None);
    unknown(&format!("fetch {x} and put it into the box"), "fetch", 0, None);
    unknown(&format!("put {x} gingerly in the box"), "gingerly", 4, None);
    unknown(&format!("plaec {x} in the box"), "plaec", 0, Some("place"));

    // An object the scene does not have: the message lists what it has.
    let absent = Colour::ALL
        .iter()
        .flat_map(|c| [Shape::Cube, Shape::Brick, Shape::Cylinder].map(|s| (*c, s)))
        .find(|(c, s)| !obs.overhead.iter().any(|t| t.colour == *c && t.shape == *s))
        .unwrap();
    let phrase = object_name(absent.1, absent.0);
    let e = err(&format!("put {phrase} into the box"));
    assert!(matches!(&e, PromptError::UnknownObject { phrase: p, position: 1, .. } if *p == phrase), "{e:?}");
    let msg = e.to_string();
    assert!(msg.contains(&x) && msg.contains("the container"), "the scene's names: {msg}");
    // A colour before a word of no shape.
    let e = err("put the red banana into the box");
    assert!(matches!(&e, PromptError::UnknownObject { phrase, .. } if phrase == "red banana"), "{e:?}");

    // Several objects fit: the message names them.
    let (_, _, two_cups) = scene(Variant::PourCupToCup, 500_000);
    let e = vocab.parse("pour the cup into the cup", &two_cups).unwrap_err();
    let PromptError::Ambiguous { phrase, position: 1, matches } = &e else { panic!("{e:?}") };
    assert_eq!((phrase.as_str(), matches.len()), ("the cup", 2));
    assert!(e.to_string().contains(" or ") && e.to_string().contains("name its colour"), "{e}");
    let many = obs.overhead.iter().filter(|t| t.shape.graspable()).count();
    assert!(many > 1, "the Place scene holds a distractor beside the object");
    assert!(matches!(err("put the object into the box"), PromptError::Ambiguous { .. }));

    // Nothing to do.
    for empty in ["", "   ", "!!!", "please", "now, please."] {
        assert_eq!(err(empty), PromptError::Empty, "{empty:?}");
    }
}

/// The prompts the page's visitors typed and were refused before the lexicon.
#[test]
fn what_visitors_typed_is_understood() {
    let vocab = Vocab::suite();
    for seed in 500_000..500_040 {
        let (task, world, obs) = scene(Variant::PlaceLidClosed, seed);
        let x = world.body(task.object.unwrap()).unwrap().desc.clone();
        if (x.shape, x.colour) != (Shape::Cube, Colour::Red) {
            continue;
        }
        let own = EpisodePrompt::of_task(&vocab, &task, &world).unwrap();
        for text in ["place the red cube in the box", "put a red cube into the container"] {
            assert_eq!(EpisodePrompt::of_text(&vocab, text, &obs).unwrap().goal, own.goal, "{text}");
        }
        return;
    }
    panic!("no red cube to place among 40 validation scenes");
}

/// The horizon family's goals ("put A and B into the container and close the lid"), typed as
/// the task writes them or as people type them, start the policy as the task's own prompt:
/// the same goal tokens, `subs`' list with one "put" per object in the prompt's order, and the
/// same read-back candidates. Every word is the suite's, so the shipped models read them.
#[test]
fn horizon_prompts_read_as_typed() {
    let vocab = Vocab::suite();
    for v in Variant::HORIZON {
        for seed in [500_000, 500_001, 500_002, 500_003] {
            let (task, world, obs) = scene(v, seed);
            let own = EpisodePrompt::of_task(&vocab, &task, &world).unwrap();
            let text = task.prompt.text(&world);
            let people = text.replacen("put ", "place ", 1).replace(" into the container", " in the box");
            for typed in [text.clone(), people] {
                let got = EpisodePrompt::of_text(&vocab, &typed, &obs).unwrap_or_else(|e| panic!("{v} seed {seed}: \"{typed}\": {e}"));
                assert_eq!(got.goal, own.goal, "{v} seed {seed}: \"{typed}\"");
                assert_eq!(got.subtasks, own.subtasks, "{v} seed {seed}: \"{typed}\": subtask list");
                assert_eq!(got.candidates, own.candidates, "{v} seed {seed}: \"{typed}\": read-back candidates");
            }
            // One "put" per object named, after the "open" that `subs` is always given.
            let puts = own.candidates.iter().filter(|(_, t)| t.starts_with("put ")).count();
            assert_eq!(puts, task.placed.len(), "{v} seed {seed}: \"{text}\"");
        }
    }
}

/// The relational family's goals, typed as the task writes them or as people type them ("place
/// all the red things in the box", "move everything that isn't a cylinder into the bin"), start
/// the policy as the task's own prompt: the same goal tokens, `subs`' list putting in exactly
/// the objects the relation picks, and a "put" for every object as a read-back candidate. A
/// model trained on the suite alone has no embeddings for their words and refuses them by name.
#[test]
fn relational_prompts_read_as_typed_and_suite_models_refuse_them() {
    use istar_core::sim::tasks::Relation;
    let vocab = Vocab::relational();
    let suite = Vocab::suite();
    assert_eq!(Vocab::for_model(suite.len()), suite, "a suite model's words");
    for w in ["put", "into", "open", "the", "and"] {
        assert_eq!(vocab.id(w), suite.id(w), "the suite's words keep their ids: {w}");
    }
    for v in Variant::RELATIONAL {
        for seed in [500_000, 500_001, 500_002, 500_003, 500_004] {
            let (task, world, obs) = scene(v, seed);
            let own = EpisodePrompt::of_task(&vocab, &task, &world).unwrap();
            let text = task.prompt.text(&world);
            let people = match task.relation.unwrap() {
                Relation::Colour { colour } => format!("place all the {} things in the box", colour.adjective()),
                Relation::NotShape { shape } => format!("move everything that isn't a {} into the bin", shape.noun()),
            };
            for typed in [text.clone(), people] {
                let got = EpisodePrompt::of_text(&vocab, &typed, &obs).unwrap_or_else(|e| panic!("{v} seed {seed}: \"{typed}\": {e}"));
                assert_eq!(got.goal, own.goal, "{v} seed {seed}: \"{typed}\"");
                assert_eq!(got.subtasks, own.subtasks, "{v} seed {seed}: \"{typed}\": subtask list");
                assert_eq!(got.candidates, own.candidates, "{v} seed {seed}: \"{typed}\": read-back candidates");
            }
            let err = EpisodePrompt::of_text(&suite, &text, &obs).unwrap_err().to_string();
            assert!(err.contains("unknown word"), "{v} seed {seed}: {err}");
        }
    }
}
