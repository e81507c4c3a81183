//! The real-world task suite of the paper (Table "prompts and subprompts"): ten
//! variants whose prompt states only the goal. The subtasks needed follow from the
//! initial state (is the lid open?), which a policy has to read from the scene.
//!
//! Beside the suite, the horizon family (`horizon-1` … `horizon-6`, for Proposition 1): goal
//! prompts that name one to four objects to put into the container ("put A and B into the
//! container", optionally "and close the lid"), in scenes whose lid decides whether opening
//! it comes first; variant `horizon-T` needs exactly `T` subtasks.
use crate::prelude::*;
use crate::sim::object::{Colour, ObjectDesc, ObjectId, Shape, Size};
use crate::sim::predicates as pred;
use crate::sim::prompt::{Prompt, PromptPart};
use crate::sim::world::{Background, Placement, SceneError, SceneSpec, World};
use core::fmt;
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
}

/// The pattern of the horizon family's variants, for the matches over [`Variant`].
macro_rules! horizon_variants {
    () => {
        Variant::Horizon1 | Variant::Horizon2 | Variant::Horizon3 | Variant::Horizon4 | Variant::Horizon5 | Variant::Horizon6
    };
}

/// Most objects a horizon task puts into the container (the container's four slots).
pub const HORIZON_MAX_OBJECTS: usize = 4;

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

    /// The subtasks a horizon variant needs (`T`); `None` for the suite's ten.
    pub fn horizon(self) -> Option<usize> {
        Variant::HORIZON.iter().position(|v| *v == self).map(|i| i + 1)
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
        }
    }
    /// Initial lid state, where the variant fixes it (`Some(true)` = open).
    pub fn lid_open(self) -> Option<bool> {
        match self {
            Variant::OpenLid | Variant::PlaceAndClose | Variant::PlaceLidClosed | Variant::StackPlaceLidClosed => Some(false),
            Variant::Stack => Some(false),
            Variant::CloseLid | Variant::PourCupToContainer | Variant::PlaceLidOpen | Variant::StackPlaceLidOpen => Some(true),
            Variant::PourCupToCup | horizon_variants!() => None,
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
    /// Demonstrations per variant in the paper's real-world setup (the horizon family, which
    /// the paper does not have, takes Place's 30).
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
            .copied()
            .find(|v| v.name() == s)
            .ok_or_else(|| TaskError::UnknownVariant(s.to_string()))
    }
}

/// Why a task spec was refused.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum TaskError {
    #[error("unknown task variant '{0}' (known: open-lid, close-lid, stack, pour-cup-to-cup, pour-cup-to-container, place-and-close, place-lid-closed, place-lid-open, stack-place-lid-closed, stack-place-lid-open; the horizon family horizon-1 to horizon-6)")]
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
    /// A horizon task's objects to put into the container, in the prompt's order (`object` is
    /// the first); empty for the suite's ten variants.
    pub placed: Vec<ObjectId>,
    /// A horizon task's make-up (`None` for the suite's ten).
    pub horizon: Option<HorizonShape>,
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
            // Built by `new_horizon`, which returned above; the same form for completeness.
            horizon_variants!() => horizon_prompt(&[xo], co, None),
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
        })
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
            horizon_variants!() => {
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
            horizon_variants!() => {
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
        }
    }
}
