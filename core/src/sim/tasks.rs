//! The real-world task suite of the paper (Table "prompts and subprompts"): ten
//! variants whose prompt states only the goal. The subtasks needed follow from the
//! initial state (is the lid open?), which a policy has to read from the scene.
//!
//! Beside the suite, the horizon family (`horizon-1` … `horizon-6`, for Proposition 1): goal
//! prompts that name one to four objects to put into the container ("put A and B into the
//! container", optionally "and close the lid"), in scenes whose lid decides whether opening
//! it comes first; variant `horizon-T` needs exactly `T` subtasks.
//!
//! And the relational family (`every-colour`, `not-shape` and their `-held-out` twins, for the
//! low-information regime): goal prompts that say which objects go into the container by a
//! relation over their attributes ("put every red object into the container", "put the objects
//! that are not cylinders into the container") instead of naming them, beside objects the
//! relation leaves out. The held-out twins put a colour × shape pair among the objects to move
//! that the trained twins never show ([`HELD_OUT_PAIRS`]).
use crate::prelude::*;
use crate::sim::object::{Colour, ObjectDesc, ObjectId, Shape, Size};
use crate::sim::predicates as pred;
use crate::sim::prompt::{Prompt, PromptPart};
use crate::sim::world::{Background, Placement, SceneError, SceneSpec, World};
use core::fmt;
use rand::seq::SliceRandom;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

/// A task variant of the real-world suite.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Variant {
    /// "open the lid" (lid closed).
    OpenLid,
    /// "close the lid" (lid open).
    CloseLid,
    /// "stack X on Y"; Y is a block or the closed container.
    Stack,
    /// "pour the liquid from cup A into cup B".
    PourCupToCup,
    /// "pour the liquid from the cup into the container" (lid open).
    PourCupToContainer,
    /// "put X into the container and close the lid" (lid closed: open, place, close).
    PlaceAndClose,
    /// "put X into the container" with the lid closed (open, place).
    PlaceLidClosed,
    /// "put X into the container" with the lid open (place).
    PlaceLidOpen,
    /// "stack X on Y and put them into the container", lid closed (stack, open, place).
    StackPlaceLidClosed,
    /// The same with the lid open (stack, place).
    StackPlaceLidOpen,
    /// The horizon family: "put A [and B …] into the container [and close the lid]", its
    /// scene drawn so that exactly `T` subtasks are needed (see [`Variant::horizon`]).
    #[serde(rename = "horizon-1")]
    Horizon1,
    #[serde(rename = "horizon-2")]
    Horizon2,
    #[serde(rename = "horizon-3")]
    Horizon3,
    #[serde(rename = "horizon-4")]
    Horizon4,
    #[serde(rename = "horizon-5")]
    Horizon5,
    #[serde(rename = "horizon-6")]
    Horizon6,
    /// The relational family ([`Relation`]): "put every {colour} object into the container",
    /// its scene holding one or two objects of that colour and others of other colours.
    EveryColour,
    /// [`Variant::EveryColour`] with a held-out colour × shape pair ([`HELD_OUT_PAIRS`]) among
    /// the objects to move; for evaluation only.
    EveryColourHeldOut,
    /// "put the objects that are not {shape}s into the container", its scene holding one to
    /// three objects of another shape and others of that one.
    NotShape,
    /// [`Variant::NotShape`] with a held-out colour × shape pair among the objects to move.
    NotShapeHeldOut,
}

/// The pattern of the horizon family's variants, for the matches over [`Variant`].
macro_rules! horizon_variants {
    () => {
        Variant::Horizon1 | Variant::Horizon2 | Variant::Horizon3 | Variant::Horizon4 | Variant::Horizon5 | Variant::Horizon6
    };
}

/// The pattern of the relational family's variants.
macro_rules! relational_variants {
    () => {
        Variant::EveryColour | Variant::EveryColourHeldOut | Variant::NotShape | Variant::NotShapeHeldOut
    };
}

/// Most objects a horizon task puts into the container (the container's four slots).
pub const HORIZON_MAX_OBJECTS: usize = 4;

/// Most objects a relational task puts into the container.
pub const RELATIONAL_MAX_OBJECTS: usize = 3;
/// Most subtasks a relational task needs: an "open", then a "put" per object.
pub const RELATIONAL_MAX_SUBTASKS: usize = RELATIONAL_MAX_OBJECTS + 1;

/// The shapes of the relational family's objects (small, as the horizon family's).
pub const RELATIONAL_SHAPES: [Shape; 2] = [Shape::Cube, Shape::Cylinder];

/// The colour × shape pairs that the relational family's trained variants never show, as an
/// object to move or as one to leave: each appears among the objects to move in every scene of
/// the `-held-out` twins. At most one per colour, so that every colour keeps a shape seen in
/// training.
pub const HELD_OUT_PAIRS: [(Colour, Shape); 4] =
    [(Colour::Red, Shape::Cylinder), (Colour::Green, Shape::Cube), (Colour::Blue, Shape::Cube), (Colour::Yellow, Shape::Cylinder)];

/// Whether a colour × shape pair is held out of the relational family's training scenes.
pub fn held_out(colour: Colour, shape: Shape) -> bool {
    HELD_OUT_PAIRS.contains(&(colour, shape))
}

/// What a relational goal says of the objects to put into the container.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case", tag = "kind")]
pub enum Relation {
    /// "every {colour} object": the graspable objects of this colour.
    Colour { colour: Colour },
    /// "the objects that are not {shape}s": the graspable objects of any other shape.
    NotShape { shape: Shape },
}

impl Relation {
    /// Whether an object of this shape and colour is one the relation picks.
    pub fn holds(self, shape: Shape, colour: Colour) -> bool {
        shape.graspable()
            && match self {
                Relation::Colour { colour: c } => colour == c,
                Relation::NotShape { shape: s } => shape != s,
            }
    }

    /// The words of the goal between "put" and "into".
    pub fn words(self) -> Vec<String> {
        match self {
            Relation::Colour { colour } => vec!["every".into(), colour.adjective().into(), "object".into()],
            Relation::NotShape { shape } => {
                let mut w: Vec<String> = ["the", "objects", "that", "are", "not"].iter().map(|w| w.to_string()).collect();
                w.push(plural(shape));
                w
            }
        }
    }

    /// The relation a goal's words state ("... every red object ...", "... that are not
    /// cylinders ..."), if any.
    pub fn read(words: &[&str]) -> Option<Relation> {
        for (i, w) in words.iter().enumerate() {
            match (*w, words.get(i + 1), words.get(i + 2)) {
                ("every", Some(c), Some(&"object")) => {
                    if let Some(colour) = Colour::from_adjective(c).filter(|c| Colour::OBJECT.contains(c)) {
                        return Some(Relation::Colour { colour });
                    }
                }
                ("not", Some(p), _) => {
                    if let Some(shape) = Shape::ALL.iter().copied().find(|s| s.graspable() && plural(*s) == *p) {
                        return Some(Relation::NotShape { shape });
                    }
                }
                _ => {}
            }
        }
        None
    }
}

/// A shape's noun in the plural ("cylinders").
pub fn plural(shape: Shape) -> String {
    format!("{}s", shape.noun())
}

/// How a horizon task of `T` subtasks is made up: whether the lid starts closed (an "open"
/// the prompt does not name), how many objects go in, and whether the prompt ends "and close
/// the lid"; `opens + objects + closes = T`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct HorizonShape {
    pub lid_closed: bool,
    pub objects: usize,
    pub close: bool,
}

impl HorizonShape {
    /// The subtasks it needs.
    pub fn subtasks(self) -> usize {
        self.lid_closed as usize + self.objects + self.close as usize
    }

    /// Every make-up of `t` subtasks, in a fixed order (lid open first, fewer objects first);
    /// a horizon scene draws one of them uniformly.
    pub fn all_of(t: usize) -> Vec<HorizonShape> {
        let mut out = Vec::new();
        for lid_closed in [false, true] {
            for close in [false, true] {
                let fixed = lid_closed as usize + close as usize;
                if let Some(objects) = t.checked_sub(fixed).filter(|n| (1..=HORIZON_MAX_OBJECTS).contains(n)) {
                    out.push(HorizonShape { lid_closed, objects, close });
                }
            }
        }
        out.sort_by_key(|h| (h.lid_closed, h.objects));
        out
    }
}

impl Variant {
    pub const ALL: [Variant; 10] = [
        Variant::OpenLid,
        Variant::CloseLid,
        Variant::Stack,
        Variant::PourCupToCup,
        Variant::PourCupToContainer,
        Variant::PlaceAndClose,
        Variant::PlaceLidClosed,
        Variant::PlaceLidOpen,
        Variant::StackPlaceLidClosed,
        Variant::StackPlaceLidOpen,
    ];
    /// The horizon family, `T` = 1 … 6 ([`Variant::horizon`]): not part of the suite.
    pub const HORIZON: [Variant; 6] =
        [Variant::Horizon1, Variant::Horizon2, Variant::Horizon3, Variant::Horizon4, Variant::Horizon5, Variant::Horizon6];

    /// The relational family: the two trained variants, then their held-out twins.
    pub const RELATIONAL: [Variant; 4] = [Variant::EveryColour, Variant::NotShape, Variant::EveryColourHeldOut, Variant::NotShapeHeldOut];

    /// The subtasks a horizon variant needs (`T`); `None` for the suite's ten.
    pub fn horizon(self) -> Option<usize> {
        Variant::HORIZON.iter().position(|v| *v == self).map(|i| i + 1)
    }

    /// Whether the variant is one of the relational family's.
    pub fn relational(self) -> bool {
        matches!(self, relational_variants!())
    }

    /// Whether the variant's scenes hold a colour × shape pair that training never shows
    /// ([`HELD_OUT_PAIRS`]).
    pub fn held_out(self) -> bool {
        matches!(self, Variant::EveryColourHeldOut | Variant::NotShapeHeldOut)
    }

    /// The most subtasks a task of the variant needs where that can exceed the suite's three:
    /// `T` for `horizon-T`, 4 for the relational family (an "open" and up to three "put"s);
    /// `None` for the suite's ten. Episode time limits grow with it.
    pub fn subtask_bound(self) -> Option<usize> {
        match self {
            relational_variants!() => Some(RELATIONAL_MAX_SUBTASKS),
            v => v.horizon(),
        }
    }

    /// Command-line name.
    pub fn name(self) -> &'static str {
        match self {
            Variant::OpenLid => "open-lid",
            Variant::CloseLid => "close-lid",
            Variant::Stack => "stack",
            Variant::PourCupToCup => "pour-cup-to-cup",
            Variant::PourCupToContainer => "pour-cup-to-container",
            Variant::PlaceAndClose => "place-and-close",
            Variant::PlaceLidClosed => "place-lid-closed",
            Variant::PlaceLidOpen => "place-lid-open",
            Variant::StackPlaceLidClosed => "stack-place-lid-closed",
            Variant::StackPlaceLidOpen => "stack-place-lid-open",
            Variant::Horizon1 => "horizon-1",
            Variant::Horizon2 => "horizon-2",
            Variant::Horizon3 => "horizon-3",
            Variant::Horizon4 => "horizon-4",
            Variant::Horizon5 => "horizon-5",
            Variant::Horizon6 => "horizon-6",
            Variant::EveryColour => "every-colour",
            Variant::EveryColourHeldOut => "every-colour-held-out",
            Variant::NotShape => "not-shape",
            Variant::NotShapeHeldOut => "not-shape-held-out",
        }
    }
    /// The paper's task family (the rows of its success table).
    pub fn family(self) -> &'static str {
        match self {
            Variant::OpenLid | Variant::CloseLid => "Open / Close Lid",
            Variant::Stack => "Stack",
            Variant::PourCupToCup | Variant::PourCupToContainer => "Pour",
            Variant::PlaceAndClose | Variant::PlaceLidClosed | Variant::PlaceLidOpen => "Place",
            Variant::StackPlaceLidClosed | Variant::StackPlaceLidOpen => "Stack & Place",
            horizon_variants!() => "Horizon",
            relational_variants!() => "Relational",
        }
    }
    /// Initial lid state, where the variant fixes it (`Some(true)` = open).
    pub fn lid_open(self) -> Option<bool> {
        match self {
            Variant::OpenLid | Variant::PlaceAndClose | Variant::PlaceLidClosed | Variant::StackPlaceLidClosed => Some(false),
            Variant::Stack => Some(false),
            Variant::CloseLid | Variant::PourCupToContainer | Variant::PlaceLidOpen | Variant::StackPlaceLidOpen => Some(true),
            Variant::PourCupToCup | horizon_variants!() | relational_variants!() => None,
        }
    }
    /// Whether the variant has the staged score (Place and Stack & Place).
    pub fn staged(self) -> bool {
        matches!(
            self,
            Variant::PlaceAndClose
                | Variant::PlaceLidClosed
                | Variant::PlaceLidOpen
                | Variant::StackPlaceLidClosed
                | Variant::StackPlaceLidOpen
        )
    }
    /// Demonstrations per variant in the paper's real-world setup (the horizon and relational
    /// families, which the paper does not have, take Place's 30).
    pub fn paper_demos(self) -> usize {
        match self {
            Variant::OpenLid | Variant::CloseLid | Variant::PourCupToCup | Variant::PourCupToContainer => 10,
            Variant::PlaceAndClose => 20,
            _ => 30,
        }
    }
}

impl fmt::Display for Variant {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl core::str::FromStr for Variant {
    type Err = TaskError;
    fn from_str(s: &str) -> Result<Self, TaskError> {
        Variant::ALL
            .iter()
            .chain(Variant::HORIZON.iter())
            .chain(Variant::RELATIONAL.iter())
            .copied()
            .find(|v| v.name() == s)
            .ok_or_else(|| TaskError::UnknownVariant(s.to_string()))
    }
}

/// Why a task spec was refused.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum TaskError {
    #[error("unknown task variant '{0}' (known: open-lid, close-lid, stack, pour-cup-to-cup, pour-cup-to-container, place-and-close, place-lid-closed, place-lid-open, stack-place-lid-closed, stack-place-lid-open; the horizon family horizon-1 to horizon-6; the relational family every-colour, not-shape, every-colour-held-out, not-shape-held-out)")]
    UnknownVariant(String),
    #[error("unknown object '{0}': expected '<colour> <shape>' such as 'red cube' (colours: red, green, blue, yellow, purple, orange, cyan, white; shapes: cube, brick, cylinder)")]
    UnknownObject(String),
    #[error("{0}")]
    Unsatisfiable(String),
    #[error("parameter out of range: {0}")]
    OutOfRange(String),
    #[error("could not lay out the scene: {0}")]
    Scene(#[from] SceneError),
}

/// An object named by the user: a colour and a graspable shape.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct ObjectName {
    pub colour: Colour,
    pub shape: Shape,
}

impl core::str::FromStr for ObjectName {
    type Err = TaskError;
    fn from_str(s: &str) -> Result<Self, TaskError> {
        let words: Vec<&str> = s.split_whitespace().filter(|w| *w != "the").collect();
        let err = || TaskError::UnknownObject(s.to_string());
        let [c, sh] = words.as_slice() else { return Err(err()) };
        let colour = Colour::from_adjective(c).filter(|c| Colour::OBJECT.contains(c)).ok_or_else(err)?;
        let shape = Shape::from_noun(sh).filter(|s| matches!(s, Shape::Cube | Shape::Brick | Shape::Cylinder)).ok_or_else(err)?;
        Ok(ObjectName { colour, shape })
    }
}

/// What to run: a variant, a seed, and optional choices the seed would otherwise make.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct TaskSpec {
    pub variant: Variant,
    pub seed: u64,
    /// Table background; drawn from the seed when `None`.
    pub background: Option<Background>,
    /// The object to move (X); drawn when `None`.
    pub object: Option<ObjectName>,
    /// The object to stack on (Y); drawn when `None`.
    pub target: Option<ObjectName>,
    /// Number of distractor objects (0–3).
    pub distractors: Option<usize>,
    /// Number of liquid drops in the pour tasks (30–120).
    pub drops: usize,
}

impl TaskSpec {
    pub fn new(variant: Variant, seed: u64) -> TaskSpec {
        TaskSpec { variant, seed, background: None, object: None, target: None, distractors: None, drops: 32 }
    }
}

/// What a subtask does.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case", tag = "kind")]
pub enum SubtaskKind {
    OpenLid,
    CloseLid,
    Stack {
        top: ObjectId,
        bottom: ObjectId,
    },
    Pour {
        from: ObjectId,
        to: ObjectId,
    },
    Place {
        object: ObjectId,
    },
    /// Carry a stack (grasped by its bottom object) into the container.
    PlaceStack {
        top: ObjectId,
        bottom: ObjectId,
    },
}

/// One step of a task's structure: what to do, its subprompt, and the object it is about.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Subtask {
    pub kind: SubtaskKind,
    pub prompt: Prompt,
    /// The object the subtask is about (the concept-graph node it should attend to).
    pub about: ObjectId,
}

/// Lays out a scene: the container on one side (its hinge towards ±y, so that the lid swings
/// away from the workspace), the objects spread over the other side (over the whole table
/// without a container). The first `n_required` objects must fit; a later one (a drawn
/// distractor, where `drop_extra`) that does not is left out of `objects`.
fn lay_out(
    rng: &mut ChaCha8Rng,
    objects: &mut Vec<ObjectDesc>,
    n_required: usize,
    drop_extra: bool,
    has_container: bool,
) -> Result<(Option<Placement>, Vec<Placement>), TaskError> {
    let side: f32 = if rng.random_bool(0.5) { 1.0 } else { -1.0 };
    let container = has_container.then(|| Placement {
        x: rng.random_range(0.22..0.28),
        y: side * rng.random_range(0.13..0.16),
        yaw: side * core::f32::consts::FRAC_PI_2 + rng.random_range(-0.15..0.15),
    });
    let mut placed: Vec<(f32, f32, f32)> = Vec::new(); // x, y, clearance radius
    if let Some(c) = container {
        placed.push((c.x, c.y, 0.125));
    }
    let mut placements = Vec::new();
    for (i, d) in objects.iter().enumerate() {
        let radius = d.dims.half[0].max(d.dims.half[1]) + 0.028;
        let mut found = None;
        for _ in 0..200 {
            let px = rng.random_range(0.16..0.35);
            let py = if has_container { -side * rng.random_range(-0.06..0.2) } else { rng.random_range(-0.18..0.18) };
            let ok = placed.iter().all(|(qx, qy, qr)| {
                let (dx, dy) = (px - qx, py - qy);
                (dx * dx + dy * dy).sqrt() > qr + radius
            });
            if ok {
                found = Some((px, py));
                break;
            }
        }
        let Some((px, py)) = found else {
            // A drawn distractor that does not fit is left out; a required object is an error.
            if i >= n_required && drop_extra {
                break;
            }
            return Err(TaskError::Unsatisfiable(format!("no room on the table for object {i}")));
        };
        placed.push((px, py, radius));
        let yaw = if d.shape == Shape::Cup { 0.0 } else { rng.random_range(-0.6..0.6) };
        placements.push(Placement { x: px, y: py, yaw });
    }
    objects.truncate(placements.len());
    Ok((container, placements))
}

/// A horizon task's goal prompt: "put {A} and {B} … into {container}", then "and close {lid}"
/// where it closes the lid. Every word is one of the suite's, so the suite's models read it.
fn horizon_prompt(objects: &[ObjectId], container: ObjectId, close: Option<ObjectId>) -> Prompt {
    let mut parts = vec![PromptPart::Word("put".into())];
    for (i, o) in objects.iter().enumerate() {
        if i > 0 {
            parts.push(PromptPart::Word("and".into()));
        }
        parts.push(PromptPart::Object(*o));
    }
    parts.extend([PromptPart::Word("into".into()), PromptPart::Object(container)]);
    if let Some(lid) = close {
        parts.extend([PromptPart::Word("and".into()), PromptPart::Word("close".into()), PromptPart::Object(lid)]);
    }
    Prompt { parts }
}

/// The subprompt templates of the suite, in a fixed order: the subtask vocabulary.
pub const SUBTASK_TEMPLATES: [&str; 6] = [
    "open {0}",
    "close {0}",
    "stack {0} on {1}",
    "pour the liquid from {0} into {1}",
    "put {0} into {1}",
    "put the stacked objects into {0}",
];

/// A task instantiated from a spec: the scene to build, the goal prompt and the roles.
#[derive(Clone, Debug)]
pub struct Task {
    pub spec: TaskSpec,
    pub scene: SceneSpec,
    pub prompt: Prompt,
    /// X: the object moved (the source cup in pour tasks).
    pub object: Option<ObjectId>,
    /// Y: what X goes on (stack) or into (pour).
    pub target: Option<ObjectId>,
    pub container: Option<ObjectId>,
    pub lid: Option<ObjectId>,
    /// A horizon task's objects to put into the container, in the prompt's order, or a
    /// relational task's, in the scene's (`object` is the first); empty for the suite's ten.
    pub placed: Vec<ObjectId>,
    /// A horizon or relational task's make-up: whether the lid starts closed and how many
    /// objects go in (`None` for the suite's ten).
    pub horizon: Option<HorizonShape>,
    /// A relational task's relation, which `placed` satisfies and the scene's other objects do
    /// not (`None` elsewhere).
    pub relation: Option<Relation>,
}

const STACK_ON_CONTAINER: f64 = 0.3;

impl Task {
    /// Samples the scene for a spec; every random choice comes from `spec.seed`.
    pub fn new(spec: &TaskSpec) -> Result<Task, TaskError> {
        let v = spec.variant;
        if let Some(d) = spec.distractors {
            if d > 3 {
                return Err(TaskError::OutOfRange(format!("distractors = {d}, expected 0 to 3")));
            }
        }
        if !(30..=120).contains(&spec.drops) {
            return Err(TaskError::OutOfRange(format!("drops = {}, expected 30 to 120", spec.drops)));
        }
        let mut rng = ChaCha8Rng::seed_from_u64(spec.seed);
        let background = spec.background.unwrap_or(if rng.random_bool(0.5) { Background::Wood } else { Background::Mat });
        if let Some(t) = v.horizon() {
            return Task::new_horizon(spec, t, background, rng);
        }
        if v.relational() {
            return Task::new_relational(spec, background, rng);
        }
        let needs_x = !matches!(v, Variant::OpenLid | Variant::CloseLid);
        let pours = matches!(v, Variant::PourCupToCup | Variant::PourCupToContainer);
        let stacks = matches!(v, Variant::Stack | Variant::StackPlaceLidClosed | Variant::StackPlaceLidOpen);
        if (spec.object.is_some() && (!needs_x || pours)) || (spec.target.is_some() && !stacks) {
            return Err(TaskError::Unsatisfiable(format!(
                "variant {v} takes {}",
                if stacks {
                    "--object and --target"
                } else if needs_x && !pours {
                    "--object only"
                } else {
                    "no object names"
                }
            )));
        }
        if let (Some(a), Some(b)) = (spec.object, spec.target) {
            if a == b {
                return Err(TaskError::Unsatisfiable(format!("cannot stack the {} {} on itself", a.colour, a.shape)));
            }
        }
        if v == Variant::StackPlaceLidClosed || v == Variant::StackPlaceLidOpen {
            if let Some(t) = spec.target {
                if t.shape == Shape::Cylinder {
                    return Err(TaskError::Unsatisfiable("a stack to carry needs a cube or brick at the bottom".into()));
                }
            }
        }

        let mut colours: Vec<Colour> = Colour::OBJECT.to_vec();
        fn take_colour(colours: &mut Vec<Colour>, rng: &mut ChaCha8Rng, want: Option<Colour>) -> Colour {
            let c = match want {
                Some(c) => c,
                None => colours[rng.random_range(0..colours.len())],
            };
            colours.retain(|x| *x != c);
            c
        }
        // Reserve the named colours first so that drawn ones differ from them.
        let named: Vec<Colour> = [spec.object, spec.target].iter().flatten().map(|n| n.colour).collect();
        let mut objects: Vec<ObjectDesc> = Vec::new();
        let mut x = None;
        let mut y = None;
        let stack_on_container = v == Variant::Stack && spec.target.is_none() && rng.random_bool(STACK_ON_CONTAINER);
        for c in &named {
            colours.retain(|x| x != c);
        }
        if pours {
            let c = take_colour(&mut colours, &mut rng, None);
            objects.push(ObjectDesc::new(Shape::Cup, c, Size::Medium));
            x = Some(0);
            if v == Variant::PourCupToCup {
                let c = take_colour(&mut colours, &mut rng, None);
                objects.push(ObjectDesc::new(Shape::Cup, c, Size::Large));
                y = Some(1);
            }
        } else if needs_x {
            let (shape, size) = match spec.object {
                Some(n) => (n.shape, Size::Medium),
                None => {
                    let shapes: &[Shape] = if stacks { &[Shape::Cube] } else { &[Shape::Cube, Shape::Cylinder, Shape::Brick] };
                    (shapes[rng.random_range(0..shapes.len())], if stacks { Size::Small } else { Size::Medium })
                }
            };
            let c = take_colour(&mut colours, &mut rng, spec.object.map(|n| n.colour));
            objects.push(ObjectDesc::new(shape, c, size));
            x = Some(0);
            if stacks && !stack_on_container {
                let shape = spec.target.map(|n| n.shape).unwrap_or(if rng.random_bool(0.5) { Shape::Cube } else { Shape::Brick });
                let c = take_colour(&mut colours, &mut rng, spec.target.map(|n| n.colour));
                objects.push(ObjectDesc::new(shape, c, Size::Large));
                y = Some(1);
            }
        }
        let n_required = objects.len();
        let n_distract = spec.distractors.unwrap_or_else(|| rng.random_range(1..=2));
        for _ in 0..n_distract {
            let c = take_colour(&mut colours, &mut rng, None);
            objects.push(ObjectDesc::new(background.distractor_shape(), c, Size::Small));
        }
        let has_container = v != Variant::PourCupToCup;
        let lid_open = v.lid_open().unwrap_or(false);
        let (container, placements) = lay_out(&mut rng, &mut objects, n_required, spec.distractors.is_none(), has_container)?;
        let n = objects.len() as u16;
        let container_id = has_container.then_some(ObjectId(n));
        let lid_id = has_container.then_some(ObjectId(n + 1));
        let x_id = x.map(|i| ObjectId(i as u16));
        let y_id = if stack_on_container { container_id } else { y.map(|i| ObjectId(i as u16)) };
        let scene = SceneSpec {
            background,
            objects: objects.into_iter().zip(placements).collect(),
            container: container.map(|p| (p, lid_open)),
            liquid_in: pours.then_some(0),
            drops: spec.drops,
            home: [0.22, 0.0, 0.22],
        };
        let (xo, yo, co, lo) =
            (x_id.unwrap_or(ObjectId(0)), y_id.unwrap_or(ObjectId(0)), container_id.unwrap_or(ObjectId(0)), lid_id.unwrap_or(ObjectId(0)));
        let prompt = match v {
            Variant::OpenLid => Prompt::from_template("open {0}", &[lo]),
            Variant::CloseLid => Prompt::from_template("close {0}", &[lo]),
            Variant::Stack => Prompt::from_template("stack {0} on {1}", &[xo, yo]),
            Variant::PourCupToCup => Prompt::from_template("pour the liquid from {0} into {1}", &[xo, yo]),
            Variant::PourCupToContainer => Prompt::from_template("pour the liquid from {0} into {1}", &[xo, co]),
            Variant::PlaceAndClose => Prompt::from_template("put {0} into {1} and close {2}", &[xo, co, lo]),
            Variant::PlaceLidClosed | Variant::PlaceLidOpen => Prompt::from_template("put {0} into {1}", &[xo, co]),
            Variant::StackPlaceLidClosed | Variant::StackPlaceLidOpen => {
                Prompt::from_template("stack {0} on {1} and put them into {2}", &[xo, yo, co])
            }
            // Built by `new_horizon` and `new_relational`, which returned above; the same form
            // for completeness.
            horizon_variants!() | relational_variants!() => horizon_prompt(&[xo], co, None),
        };
        let target = if v == Variant::PourCupToContainer { container_id } else { y_id };
        Ok(Task {
            spec: spec.clone(),
            scene,
            prompt,
            object: x_id,
            target,
            container: container_id,
            lid: lid_id,
            placed: Vec::new(),
            horizon: None,
            relation: None,
        })
    }

    /// A horizon task of `t` subtasks: its make-up drawn from [`HorizonShape::all_of`], then
    /// its objects (small cubes and cylinders of distinct colours), 0 or 1 distractor, and the
    /// layout, all from the spec's seed.
    fn new_horizon(spec: &TaskSpec, t: usize, background: Background, mut rng: ChaCha8Rng) -> Result<Task, TaskError> {
        let v = spec.variant;
        if spec.object.is_some() || spec.target.is_some() {
            return Err(TaskError::Unsatisfiable(format!("variant {v} takes no object names (its objects are drawn from the seed)")));
        }
        let shapes = HorizonShape::all_of(t);
        let shape = *shapes.get(rng.random_range(0..shapes.len().max(1))).ok_or_else(|| TaskError::OutOfRange(format!("horizon {t}")))?;
        let mut colours: Vec<Colour> = Colour::OBJECT.to_vec();
        let mut objects = Vec::new();
        for _ in 0..shape.objects {
            let c = colours.remove(rng.random_range(0..colours.len()));
            let form = if rng.random_bool(0.5) { Shape::Cube } else { Shape::Cylinder };
            objects.push(ObjectDesc::new(form, c, Size::Small));
        }
        let n_distract = spec.distractors.unwrap_or_else(|| rng.random_range(0..=1));
        for _ in 0..n_distract {
            let c = colours.remove(rng.random_range(0..colours.len()));
            objects.push(ObjectDesc::new(background.distractor_shape(), c, Size::Small));
        }
        let (container, placements) = lay_out(&mut rng, &mut objects, shape.objects, spec.distractors.is_none(), true)?;
        let n = objects.len() as u16;
        let (container_id, lid_id) = (ObjectId(n), ObjectId(n + 1));
        let placed: Vec<ObjectId> = (0..shape.objects as u16).map(ObjectId).collect();
        let scene = SceneSpec {
            background,
            objects: objects.into_iter().zip(placements).collect(),
            container: container.map(|p| (p, !shape.lid_closed)),
            liquid_in: None,
            drops: spec.drops,
            home: [0.22, 0.0, 0.22],
        };
        let prompt = horizon_prompt(&placed, container_id, shape.close.then_some(lid_id));
        Ok(Task {
            spec: spec.clone(),
            scene,
            prompt,
            object: placed.first().copied(),
            target: None,
            container: Some(container_id),
            lid: Some(lid_id),
            placed,
            horizon: Some(shape),
            relation: None,
        })
    }

    /// A relational task: its relation, then the objects it picks (one to
    /// [`RELATIONAL_MAX_OBJECTS`]) and those it leaves (one or two, four objects at most;
    /// `spec.distractors` sets how many, 0 to 3, where they fit), in an order drawn so that an
    /// object's slot says nothing, and the lid closed half of the time; all from the spec's
    /// seed. The trained variants never show a pair of [`HELD_OUT_PAIRS`]; their held-out twins
    /// show one among the objects to move.
    fn new_relational(spec: &TaskSpec, background: Background, mut rng: ChaCha8Rng) -> Result<Task, TaskError> {
        let v = spec.variant;
        if spec.object.is_some() || spec.target.is_some() {
            return Err(TaskError::Unsatisfiable(format!("variant {v} takes no object names (its objects are drawn from the seed)")));
        }
        let held = v.held_out();
        let lid_closed = rng.random_bool(0.5);
        let pick = |rng: &mut ChaCha8Rng, from: &[Colour]| from[rng.random_range(0..from.len())];
        let mut moved: Vec<(Shape, Colour)> = Vec::new();
        let relation = match v {
            Variant::EveryColour | Variant::EveryColourHeldOut => {
                let colours: Vec<Colour> = if held { HELD_OUT_PAIRS.iter().map(|p| p.0).collect() } else { Colour::OBJECT.to_vec() };
                let colour = pick(&mut rng, &colours);
                // The held-out twin's pair first; the trained one's shapes are those seen.
                let mut shapes: Vec<Shape> = RELATIONAL_SHAPES.iter().copied().filter(|s| !held_out(colour, *s)).collect();
                if held {
                    let h = HELD_OUT_PAIRS.iter().find(|p| p.0 == colour).map(|p| p.1).unwrap_or(Shape::Cube);
                    moved.push((h, colour));
                } else {
                    let s = shapes.remove(rng.random_range(0..shapes.len()));
                    moved.push((s, colour));
                }
                if rng.random_bool(0.5) {
                    if let Some(s) = RELATIONAL_SHAPES.iter().copied().find(|s| !moved.iter().any(|m| m.0 == *s) && !held_out(colour, *s)) {
                        moved.push((s, colour));
                    }
                }
                Relation::Colour { colour }
            }
            _ => {
                let shape = RELATIONAL_SHAPES[rng.random_range(0..RELATIONAL_SHAPES.len())];
                let other = RELATIONAL_SHAPES.iter().copied().find(|s| *s != shape).unwrap_or(Shape::Cube);
                let n = rng.random_range(1..=RELATIONAL_MAX_OBJECTS);
                let mut seen: Vec<Colour> = Colour::OBJECT.iter().copied().filter(|c| !held_out(*c, other)).collect();
                if held {
                    let unseen: Vec<Colour> = HELD_OUT_PAIRS.iter().filter(|p| p.1 == other).map(|p| p.0).collect();
                    moved.push((other, pick(&mut rng, &unseen)));
                }
                while moved.len() < n {
                    let c = seen.remove(rng.random_range(0..seen.len()));
                    moved.push((other, c));
                }
                Relation::NotShape { shape }
            }
        };
        // The objects it leaves: pairs that are never held out, distinct from every other; one
        // or two drawn, four objects at most (five do not always fit beside the container).
        let n_left = spec.distractors.unwrap_or_else(|| rng.random_range(1..=2).min(RELATIONAL_MAX_OBJECTS + 1 - moved.len()));
        let mut left: Vec<(Shape, Colour)> = Vec::new();
        let candidates: Vec<(Shape, Colour)> = RELATIONAL_SHAPES
            .iter()
            .flat_map(|s| Colour::OBJECT.iter().map(move |c| (*s, *c)))
            .filter(|(s, c)| !relation.holds(*s, *c) && !held_out(*c, *s))
            .collect();
        for _ in 0..n_left {
            let free: Vec<(Shape, Colour)> = candidates.iter().copied().filter(|p| !left.contains(p)).collect();
            if free.is_empty() {
                break;
            }
            left.push(free[rng.random_range(0..free.len())]);
        }
        let mut all: Vec<((Shape, Colour), bool)> = moved.iter().map(|p| (*p, true)).chain(left.iter().map(|p| (*p, false))).collect();
        all.shuffle(&mut rng);
        let mut objects: Vec<ObjectDesc> = all.iter().map(|((s, c), _)| ObjectDesc::new(*s, *c, Size::Small)).collect();
        let n_objects = objects.len();
        let (container, placements) = lay_out(&mut rng, &mut objects, n_objects, false, true)?;
        let n = objects.len() as u16;
        let (container_id, lid_id) = (ObjectId(n), ObjectId(n + 1));
        let placed: Vec<ObjectId> = all.iter().enumerate().filter(|(_, (_, m))| *m).map(|(i, _)| ObjectId(i as u16)).collect();
        let scene = SceneSpec {
            background,
            objects: objects.into_iter().zip(placements).collect(),
            container: container.map(|p| (p, !lid_closed)),
            liquid_in: None,
            drops: spec.drops,
            home: [0.22, 0.0, 0.22],
        };
        let mut parts = vec![PromptPart::Word("put".into())];
        parts.extend(relation.words().into_iter().map(PromptPart::Word));
        parts.extend([PromptPart::Word("into".into()), PromptPart::Object(container_id)]);
        Ok(Task {
            spec: spec.clone(),
            scene,
            prompt: Prompt { parts },
            object: placed.first().copied(),
            target: None,
            container: Some(container_id),
            lid: Some(lid_id),
            horizon: Some(HorizonShape { lid_closed, objects: placed.len(), close: false }),
            placed,
            relation: Some(relation),
        })
    }

    /// How many of a relational task's left-out objects are in the container (`None` for other
    /// tasks): what a policy that did not resolve the relation put in.
    pub fn left_out_inside(&self, w: &World) -> Option<u32> {
        self.relation.map(|_| self.left_out().iter().filter(|o| pred::in_container(w, **o)).count() as u32)
    }

    /// A relational task's objects that its relation leaves out (empty for other tasks).
    pub fn left_out(&self) -> Vec<ObjectId> {
        if self.relation.is_none() {
            return Vec::new();
        }
        (0..self.scene.objects.len() as u16).map(ObjectId).filter(|o| !self.placed.contains(o)).collect()
    }

    /// Builds the world for this task.
    pub fn build(&self) -> Result<World, TaskError> {
        Ok(World::new(&self.scene)?)
    }

    fn subtask(&self, kind: SubtaskKind) -> Subtask {
        let c = self.container.unwrap_or(ObjectId(0));
        let l = self.lid.unwrap_or(ObjectId(0));
        let (prompt, about) = match kind {
            SubtaskKind::OpenLid => (Prompt::from_template(SUBTASK_TEMPLATES[0], &[l]), l),
            SubtaskKind::CloseLid => (Prompt::from_template(SUBTASK_TEMPLATES[1], &[l]), l),
            SubtaskKind::Stack { top, bottom } => (Prompt::from_template(SUBTASK_TEMPLATES[2], &[top, bottom]), top),
            SubtaskKind::Pour { from, to } => (Prompt::from_template(SUBTASK_TEMPLATES[3], &[from, to]), from),
            SubtaskKind::Place { object } => (Prompt::from_template(SUBTASK_TEMPLATES[4], &[object, c]), object),
            SubtaskKind::PlaceStack { bottom, .. } => (Prompt::from_template(SUBTASK_TEMPLATES[5], &[c]), bottom),
        };
        Subtask { kind, prompt, about }
    }

    /// The subtask sequence that reaches the goal from the world's current state.
    /// This is the structure a policy must infer: it depends on the lid, which the
    /// prompt does not mention.
    pub fn plan(&self, w: &World) -> Vec<Subtask> {
        let open = pred::lid_open(w);
        let x = self.object.unwrap_or(ObjectId(0));
        let y = self.target.unwrap_or(ObjectId(0));
        let mut kinds = Vec::new();
        match self.spec.variant {
            Variant::OpenLid => {
                if !open {
                    kinds.push(SubtaskKind::OpenLid)
                }
            }
            Variant::CloseLid => {
                if !pred::lid_closed(w) {
                    kinds.push(SubtaskKind::CloseLid)
                }
            }
            Variant::Stack => kinds.push(SubtaskKind::Stack { top: x, bottom: y }),
            Variant::PourCupToCup | Variant::PourCupToContainer => {
                if self.spec.variant == Variant::PourCupToContainer && !open {
                    kinds.push(SubtaskKind::OpenLid);
                }
                kinds.push(SubtaskKind::Pour { from: x, to: y })
            }
            Variant::PlaceAndClose | Variant::PlaceLidClosed | Variant::PlaceLidOpen => {
                if !open {
                    kinds.push(SubtaskKind::OpenLid);
                }
                kinds.push(SubtaskKind::Place { object: x });
                if self.spec.variant == Variant::PlaceAndClose {
                    kinds.push(SubtaskKind::CloseLid);
                }
            }
            Variant::StackPlaceLidClosed | Variant::StackPlaceLidOpen => {
                kinds.push(SubtaskKind::Stack { top: x, bottom: y });
                if !open {
                    kinds.push(SubtaskKind::OpenLid);
                }
                kinds.push(SubtaskKind::PlaceStack { top: x, bottom: y });
            }
            horizon_variants!() | relational_variants!() => {
                // What is not in yet goes in (the lid opened first where it is closed), then
                // the lid is closed where the prompt says so: it will be open by then unless
                // nothing is left to do and it is closed already.
                let left: Vec<ObjectId> = self.placed.iter().copied().filter(|o| !pred::in_container(w, *o)).collect();
                if !left.is_empty() && !open {
                    kinds.push(SubtaskKind::OpenLid);
                }
                kinds.extend(left.into_iter().map(|object| SubtaskKind::Place { object }));
                if self.horizon.is_some_and(|h| h.close) && (!kinds.is_empty() || !pred::lid_closed(w)) {
                    kinds.push(SubtaskKind::CloseLid);
                }
            }
        }
        kinds.into_iter().map(|k| self.subtask(k)).collect()
    }

    /// The subtask list an instruction-following baseline is given (`subs`): the family's full
    /// structure with every prerequisite, written for the lid closed. It does not adapt to the
    /// scene, which is the point of the comparison: with the lid open its "open" is redundant.
    pub fn full_plan(&self) -> Vec<Subtask> {
        let x = self.object.unwrap_or(ObjectId(0));
        let y = self.target.unwrap_or(ObjectId(0));
        let kinds = match self.spec.variant {
            Variant::OpenLid => vec![SubtaskKind::OpenLid],
            Variant::CloseLid => vec![SubtaskKind::CloseLid],
            Variant::Stack => vec![SubtaskKind::Stack { top: x, bottom: y }],
            Variant::PourCupToCup => vec![SubtaskKind::Pour { from: x, to: y }],
            Variant::PourCupToContainer => vec![SubtaskKind::OpenLid, SubtaskKind::Pour { from: x, to: y }],
            Variant::PlaceAndClose => {
                vec![SubtaskKind::OpenLid, SubtaskKind::Place { object: x }, SubtaskKind::CloseLid]
            }
            Variant::PlaceLidClosed | Variant::PlaceLidOpen => {
                vec![SubtaskKind::OpenLid, SubtaskKind::Place { object: x }]
            }
            Variant::StackPlaceLidClosed | Variant::StackPlaceLidOpen => {
                vec![SubtaskKind::Stack { top: x, bottom: y }, SubtaskKind::OpenLid, SubtaskKind::PlaceStack { top: x, bottom: y }]
            }
            horizon_variants!() | relational_variants!() => {
                let mut kinds = vec![SubtaskKind::OpenLid];
                kinds.extend(self.placed.iter().map(|o| SubtaskKind::Place { object: *o }));
                if self.horizon.is_some_and(|h| h.close) {
                    kinds.push(SubtaskKind::CloseLid);
                }
                kinds
            }
        };
        kinds.into_iter().map(|k| self.subtask(k)).collect()
    }

    /// The task's subtask vocabulary: every subtask its roles allow, whatever the lid state.
    /// Labellers choose a segment's label from it and read-back compares with it.
    pub fn vocabulary(&self) -> Vec<Subtask> {
        let mut kinds = Vec::new();
        if self.lid.is_some() {
            kinds.extend([SubtaskKind::OpenLid, SubtaskKind::CloseLid]);
        }
        let v = self.spec.variant;
        match (self.object, self.target) {
            (Some(x), Some(y)) if matches!(v, Variant::PourCupToCup | Variant::PourCupToContainer) => {
                kinds.push(SubtaskKind::Pour { from: x, to: y })
            }
            (Some(x), Some(y)) => {
                kinds.push(SubtaskKind::Stack { top: x, bottom: y });
                if self.container.is_some() && self.container != Some(y) {
                    kinds.push(SubtaskKind::PlaceStack { top: x, bottom: y });
                }
            }
            // A relational task: a "put" for every object of the scene, so that reading back
            // the right one means resolving the relation.
            _ if self.relation.is_some() => {
                kinds.extend((0..self.scene.objects.len() as u16).map(|o| SubtaskKind::Place { object: ObjectId(o) }))
            }
            _ if !self.placed.is_empty() => kinds.extend(self.placed.iter().map(|o| SubtaskKind::Place { object: *o })),
            (Some(x), None) if self.container.is_some() => kinds.push(SubtaskKind::Place { object: x }),
            _ => {}
        }
        kinds.into_iter().map(|k| self.subtask(k)).collect()
    }

    /// Whether a subtask's effect holds in the world.
    pub fn subtask_done(&self, w: &World, s: &Subtask) -> bool {
        match s.kind {
            SubtaskKind::OpenLid => pred::lid_open(w),
            SubtaskKind::CloseLid => pred::lid_closed(w),
            SubtaskKind::Stack { top, bottom } => pred::on_top(w, top, bottom),
            SubtaskKind::Pour { from, to } => pred::poured(w, from, to),
            SubtaskKind::Place { object } => pred::in_container(w, object),
            SubtaskKind::PlaceStack { top, bottom } => pred::in_container(w, bottom) && pred::in_container(w, top),
        }
    }

    /// Whether the goal holds: the variant's success check.
    pub fn success(&self, w: &World) -> bool {
        let x = self.object.unwrap_or(ObjectId(0));
        let y = self.target.unwrap_or(ObjectId(0));
        match self.spec.variant {
            Variant::OpenLid => pred::lid_open(w),
            Variant::CloseLid => pred::lid_closed(w),
            Variant::Stack => pred::on_top(w, x, y),
            Variant::PourCupToCup | Variant::PourCupToContainer => pred::poured(w, x, y),
            Variant::PlaceAndClose => pred::in_container(w, x) && pred::lid_closed(w),
            Variant::PlaceLidClosed | Variant::PlaceLidOpen => pred::in_container(w, x),
            Variant::StackPlaceLidClosed | Variant::StackPlaceLidOpen => {
                pred::in_container(w, x) && pred::in_container(w, y) && pred::on_top(w, x, y)
            }
            horizon_variants!() => {
                self.placed.iter().all(|o| pred::in_container(w, *o)) && (!self.horizon.is_some_and(|h| h.close) || pred::lid_closed(w))
            }
            // Every object the relation picks in, and none that it leaves.
            relational_variants!() => {
                self.placed.iter().all(|o| pred::in_container(w, *o)) && !self.left_out().iter().any(|o| pred::in_container(w, *o))
            }
        }
    }
}
