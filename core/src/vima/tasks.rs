//! The VIMA-style tasks: scene sampling from a seed, the multimodal prompt, the goal
//! stages that the success check and the oracle read, and the horizon.
//!
//! Every task is pick-and-place, as in VIMA-Bench. Its goal is a list of [`Stage`]s reached
//! in order (most tasks have one); a stage is a set of [`Goal`]s that must hold together
//! after a primitive. The two sweeping tasks of VIMA-Bench are left out: see [`VimaTask`].
use crate::prelude::*;
use crate::sim::object::{Colour, ObjectDesc, ObjectId, Shape, Size};
use crate::sim::world::{Background, Placement, SceneSpec, World};
use crate::vima::levels::{Level, Split};
use crate::vima::objects::{self as objs, clearance_radius, symmetry, yaw_error};
use crate::vima::prompt::{Arrangement, MultiPrompt, Shown, Slot};
pub use crate::vima::task::{VimaError, VimaTask};
use rand::{Rng, RngCore, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

/// The `n` episodes of one task in a split, from the master seed. The same seed gives the
/// same list; different splits and tasks draw from different streams.
pub fn episodes(split: Split, task: VimaTask, seed: u64, n: usize) -> Result<Vec<VimaSpec>, VimaError> {
    if !split.tasks().contains(&task) {
        let why = if task.held_out() { "it is one of L4's held-out templates" } else { "L4 has only the held-out templates" };
        return Err(VimaError::NotInSplit { task, split: split.name(), why });
    }
    let t = VimaTask::ALL.iter().position(|x| *x == task).unwrap_or(0) as u64;
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    rng.set_stream(split.stream() * 64 + t);
    Ok((0..n).map(|_| VimaSpec::new(task, split, rng.next_u64())).collect())
}

/// Every task's `n` episodes of a split, task by task.
pub fn split_episodes(split: Split, seed: u64, n: usize) -> Vec<VimaSpec> {
    split.tasks().iter().flat_map(|t| episodes(split, *t, seed, n).unwrap_or_default()).collect()
}

/// One episode to run: a task, the split whose objects it draws, and the seed of every
/// random choice (objects, poses, words, angles).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct VimaSpec {
    pub task: VimaTask,
    pub split: Split,
    pub seed: u64,
    /// Distractor objects (0–3); drawn per task when `None`.
    pub distractors: Option<usize>,
}

impl VimaSpec {
    pub fn new(task: VimaTask, split: Split, seed: u64) -> VimaSpec {
        VimaSpec { task, split, seed, distractors: None }
    }
}

/// Position tolerance of the pose goals, metres.
pub const POSE_TOLERANCE: f32 = 0.03;
/// Heading tolerance of the pose goals, radians (15°, as in VIMA-Bench).
pub const YAW_TOLERANCE: f32 = 15.0 * core::f32::consts::PI / 180.0;
/// The turns `rotate` and `twist` ask for, degrees.
pub const ANGLES: [u32; 4] = [30, 60, 120, 150];
/// Made-up words for `novel_noun` and `novel_adj`.
pub const NOVEL_NOUNS: [&str; 6] = ["dax", "blicket", "wug", "zup", "fep", "toma"];
pub const NOVEL_ADJECTIVES: [&str; 4] = ["daxer", "blicker", "wuggier", "zupper"];

/// What must hold after a primitive.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case", tag = "kind")]
pub enum Goal {
    /// The object rests on the table at this pose: position within `tolerance`, heading
    /// within [`YAW_TOLERANCE`] modulo the shape's symmetry.
    At { object: ObjectId, placement: Placement, tolerance: f32 },
    /// The object rests on (tile, plate) or within (frame) the base, not held. `slot` is where
    /// the oracle puts it, in the base's frame (two objects into one base go side by side).
    Inside { object: ObjectId, base: ObjectId, slot: [f32; 2] },
}

impl Goal {
    /// The object the goal is about.
    pub fn object(&self) -> ObjectId {
        match *self {
            Goal::At { object, .. } | Goal::Inside { object, .. } => object,
        }
    }

    /// Whether the goal holds in the world.
    pub fn holds(&self, w: &World) -> bool {
        if w.grasped() == Some(self.object()) {
            return false;
        }
        let Some(body) = w.body(self.object()) else { return false };
        let p = w.pose(self.object());
        match *self {
            Goal::At { placement, tolerance, .. } => {
                let (dx, dy) = (p.translation.x - placement.x, p.translation.y - placement.y);
                let yaw = yaw_of(&p);
                libm::sqrtf(dx * dx + dy * dy) < tolerance
                    && yaw_error(body.desc.shape, yaw, placement.yaw) < YAW_TOLERANCE
                    && p.translation.z.abs() < 0.01
            }
            Goal::Inside { base, .. } => inside(w, self.object(), base),
        }
    }
}

/// The object's origin lies over the base's inner area and rests at its top face (within the
/// walls, on the table, for a frame).
pub fn inside(w: &World, obj: ObjectId, base: ObjectId) -> bool {
    let Some(b) = w.body(base) else { return false };
    let h = b.desc.dims.half;
    let local = w.pose(base).inverse_transform_point(w.pose(obj).translation);
    let (over, floor) = match b.desc.shape {
        Shape::Plate => (libm::sqrtf(local.x * local.x + local.y * local.y) < h[0] - 0.008, 2.0 * h[2]),
        Shape::Frame => {
            let inner = h[0] - crate::sim::world::FRAME_WALL - 0.002;
            (local.x.abs() < inner && local.y.abs() < inner, 0.0)
        }
        _ => (local.x.abs() < h[0] - 0.008 && local.y.abs() < h[1] - 0.008, 2.0 * h[2]),
    };
    over && local.z > floor - 0.005 && local.z < floor + 0.02
}

/// Heading of a pose about the vertical.
pub fn yaw_of(p: &rapier3d::prelude::Pose) -> f32 {
    crate::sim::expert::yaw_of(p)
}

/// A set of goals that must hold together; stages are reached in order.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Stage {
    pub goals: Vec<Goal>,
    /// Goals whose holding before the stage is due breaks the order (the ordered tasks).
    pub watch: Vec<Goal>,
}

impl Stage {
    pub fn holds(&self, w: &World) -> bool {
        self.goals.iter().all(|g| g.holds(w))
    }
}

/// A task instantiated from a spec.
#[derive(Clone, Debug)]
pub struct VimaInstance {
    pub spec: VimaSpec,
    pub scene: SceneSpec,
    pub prompt: MultiPrompt,
    pub stages: Vec<Stage>,
    /// Primitives the oracle needs.
    pub oracle_steps: usize,
}

impl VimaInstance {
    /// Samples the task for a spec; every random choice comes from `spec.seed`.
    pub fn new(spec: &VimaSpec) -> Result<VimaInstance, VimaError> {
        if spec.task.held_out() && spec.split != Split::Eval(Level::L4) {
            return Err(VimaError::NotInSplit {
                task: spec.task,
                split: spec.split.name(),
                why: "it is one of L4's held-out templates (novel_adj_and_noun, follow_motion, same_texture)",
            });
        }
        if !spec.task.held_out() && spec.split == Split::Eval(Level::L4) {
            return Err(VimaError::NotInSplit { task: spec.task, split: spec.split.name(), why: "L4 has only the held-out templates" });
        }
        if let Some(d) = spec.distractors {
            if d > 3 {
                return Err(VimaError::OutOfRange(format!("distractors = {d}, expected 0 to 3")));
            }
        }
        // A scene that does not fit is drawn again from the same stream (still a function of the seed).
        let mut rng = ChaCha8Rng::seed_from_u64(spec.seed);
        let mut last = None;
        for _ in 0..20 {
            match sample(spec, &mut rng) {
                Ok(i) => return Ok(i),
                Err(Retry::Again(why)) => last = Some(why),
                Err(Retry::Fail(e)) => return Err(e),
            }
        }
        Err(VimaError::Unsatisfiable(format!("{}: no layout fits ({})", spec.task, last.unwrap_or_default())))
    }

    /// Builds the world.
    pub fn build(&self) -> Result<World, VimaError> {
        Ok(World::new(&self.scene)?)
    }

    /// Primitives allowed: the oracle's plus two, as VIMA-Bench's `oracle_max_steps + 2`.
    pub fn horizon(&self) -> usize {
        self.oracle_steps + 2
    }

    /// Whether the order tasks watch for stages reached out of order.
    pub fn ordered(&self) -> bool {
        self.stages.iter().any(|s| !s.watch.is_empty())
    }
}

enum Retry {
    Again(String),
    Fail(VimaError),
}

impl From<VimaError> for Retry {
    fn from(e: VimaError) -> Retry {
        Retry::Fail(e)
    }
}

/// Where objects may stand: in reach of the UR3 with the gripper pointing down.
const X_RANGE: (f32, f32) = (0.15, 0.37);
const Y_RANGE: (f32, f32) = (-0.22, 0.22);
const MAX_RADIUS: f32 = 0.41;

#[derive(Clone, Copy, PartialEq)]
enum Role {
    Dragged,
    Base,
}

/// The scene under construction.
struct Builder<'a> {
    rng: &'a mut ChaCha8Rng,
    split: Split,
    /// Distractors per scene, where the spec fixes them (else each task draws its own count).
    distractors: Option<usize>,
    objects: Vec<(ObjectDesc, Placement)>,
    /// Circles (x, y, r) kept clear: the objects and the targets chosen so far.
    clear: Vec<(f32, f32, f32)>,
}

impl<'a> Builder<'a> {
    /// A shape and colour for an object of `role`. `task` objects follow the split's level
    /// rule (L2: held-out combinations, L3: a novel shape or colour); the rest, and every
    /// object of the training split, L1 and L4, are combinations seen in training.
    fn draw(&mut self, role: Role, task: bool, accept: &dyn Fn(Shape, Colour) -> bool) -> Result<(Shape, Colour), Retry> {
        let shapes: Vec<Shape> = match role {
            Role::Dragged => objs::dragged_shapes().collect(),
            Role::Base => objs::base_shapes().collect(),
        };
        let level_rule = |s: Shape, c: Colour| -> bool {
            match (self.split, task) {
                (Split::Eval(Level::L2), true) => objs::HELD_OUT_COMBINATIONS.contains(&(s, c)),
                (Split::Eval(Level::L3), true) => {
                    (objs::NOVEL_DRAGGED.contains(&s) || objs::NOVEL_BASES.contains(&s) || objs::NOVEL_COLOURS.contains(&c))
                        && (objs::colours().any(|x| x == c))
                }
                _ => objs::seen_in_training(s, c),
            }
        };
        let mut pool = Vec::new();
        for s in shapes {
            for c in objs::colours() {
                if level_rule(s, c) && accept(s, c) {
                    pool.push((s, c));
                }
            }
        }
        if pool.is_empty() {
            return Err(Retry::Again("no object fits the task's constraints".into()));
        }
        Ok(pool[self.rng.random_range(0..pool.len())])
    }

    fn spot(&mut self, r: f32, accept: &dyn Fn(f32, f32) -> bool) -> Result<(f32, f32), Retry> {
        for _ in 0..300 {
            let x = self.rng.random_range(X_RANGE.0..X_RANGE.1);
            let y = self.rng.random_range(Y_RANGE.0..Y_RANGE.1);
            if libm::sqrtf(x * x + y * y) > MAX_RADIUS || !accept(x, y) {
                continue;
            }
            if self.clear.iter().all(|(qx, qy, qr)| libm::sqrtf((x - qx) * (x - qx) + (y - qy) * (y - qy)) > qr + r) {
                return Ok((x, y));
            }
        }
        Err(Retry::Again("no room on the table".into()))
    }

    fn random_yaw(&mut self, shape: Shape) -> f32 {
        match symmetry(shape) {
            None => 0.0,
            Some(_) if shape.is_base() => self.rng.random_range(-0.4..0.4),
            Some(_) => self.rng.random_range(-core::f32::consts::PI..core::f32::consts::PI),
        }
    }

    /// Puts an object on a free spot that `accept` allows.
    fn put_where(&mut self, desc: ObjectDesc, accept: &dyn Fn(f32, f32) -> bool) -> Result<ObjectId, Retry> {
        let r = clearance_radius(desc.shape, desc.size);
        let (x, y) = self.spot(r, accept)?;
        let yaw = self.random_yaw(desc.shape);
        self.put_at(desc, Placement { x, y, yaw })
    }

    fn put(&mut self, desc: ObjectDesc) -> Result<ObjectId, Retry> {
        self.put_where(desc, &|_, _| true)
    }

    /// `n` small distractors: dragged shapes in combinations seen in training that `accept`
    /// allows, each drawn and then placed.
    fn distractors(&mut self, n: usize, accept: &dyn Fn(Shape, Colour) -> bool) -> Result<(), Retry> {
        for _ in 0..n {
            let (s, c) = self.draw(Role::Dragged, false, accept)?;
            self.put(ObjectDesc::new(s, c, Size::Small))?;
        }
        Ok(())
    }

    fn put_at(&mut self, desc: ObjectDesc, p: Placement) -> Result<ObjectId, Retry> {
        if self.objects.len() >= 16 {
            return Err(Retry::Fail(VimaError::OutOfRange("more than 16 objects".into())));
        }
        self.clear.push((p.x, p.y, clearance_radius(desc.shape, desc.size)));
        self.objects.push((desc, p));
        Ok(ObjectId(self.objects.len() as u16 - 1))
    }

    /// A new pose for an object, clear of everything so far (its own spot included), which
    /// then stays reserved.
    fn target(&mut self, id: ObjectId) -> Result<Placement, Retry> {
        let desc = self.objects[id.0 as usize].0.clone();
        let r = clearance_radius(desc.shape, desc.size);
        let (x, y) = self.spot(r, &|_, _| true)?;
        self.clear.push((x, y, r));
        let yaw = self.random_yaw(desc.shape);
        Ok(Placement { x, y, yaw })
    }

    fn desc(&self, id: ObjectId) -> &ObjectDesc {
        &self.objects[id.0 as usize].0
    }

    fn placement(&self, id: ObjectId) -> Placement {
        self.objects[id.0 as usize].1
    }

    /// The scene as an image, with some objects moved.
    fn arrangement(&self, moved: &[(ObjectId, Placement)]) -> Arrangement {
        let objects = self
            .objects
            .iter()
            .enumerate()
            .map(|(i, (d, p))| {
                let p = moved.iter().rev().find(|(id, _)| id.0 as usize == i).map(|(_, q)| *q).unwrap_or(*p);
                Shown { desc: d.clone(), placement: p }
            })
            .collect();
        Arrangement { objects }
    }

    /// `n` small task objects, each a shape and colour none of the others has, drawn and
    /// placed one after the other.
    fn distinct_dragged(&mut self, n: usize) -> Result<Vec<ObjectId>, Retry> {
        let mut ids = Vec::new();
        for _ in 0..n {
            let taken: Vec<(Shape, Colour)> = ids.iter().map(|i| (self.desc(*i).shape, self.desc(*i).colour)).collect();
            let (s, c) = self.draw(Role::Dragged, true, &|s, c| !taken.contains(&(s, c)))?;
            ids.push(self.put(ObjectDesc::new(s, c, Size::Small))?);
        }
        Ok(ids)
    }

    /// How many distractors: the spec's count, else one drawn from `lo..=hi`.
    fn n_distract(&mut self, lo: usize, hi: usize) -> usize {
        match self.distractors {
            Some(n) => n,
            None => self.rng.random_range(lo..=hi),
        }
    }

    fn pick<T: Copy>(&mut self, xs: &[T]) -> T {
        xs[self.rng.random_range(0..xs.len())]
    }
}

fn at(object: ObjectId, placement: Placement) -> Goal {
    Goal::At { object, placement, tolerance: POSE_TOLERANCE }
}

fn into(object: ObjectId, base: ObjectId, slot: usize, of: usize) -> Goal {
    let x = if of <= 1 { 0.0 } else { (slot as f32 - (of as f32 - 1.0) / 2.0) * SLOT_SPACING };
    Goal::Inside { object, base, slot: [x, 0.0] }
}

/// Distance between two objects put into one base, metres (along the base's x axis).
const SLOT_SPACING: f32 = 0.054;

fn stage(goals: Vec<Goal>) -> Stage {
    Stage { goals, watch: Vec::new() }
}

/// Angle in radians.
fn rad(deg: u32) -> f32 {
    deg as f32 * core::f32::consts::PI / 180.0
}

fn not_round(s: Shape, _: Colour) -> bool {
    symmetry(s).is_some()
}

fn sample(spec: &VimaSpec, rng: &mut ChaCha8Rng) -> Result<VimaInstance, Retry> {
    let mut b = Builder { rng, split: spec.split, distractors: spec.distractors, objects: Vec::new(), clear: Vec::new() };
    let (prompt, stages, steps) = match spec.task {
        VimaTask::VisualManipulation => visual_manipulation(&mut b)?,
        VimaTask::SceneUnderstanding => scene_understanding(&mut b)?,
        VimaTask::Rotate => rotate(&mut b)?,
        VimaTask::Rearrange | VimaTask::RearrangeThenRestore => rearrange(&mut b, spec.task)?,
        VimaTask::NovelAdj | VimaTask::NovelAdjAndNoun => novel_adjective(&mut b, spec.task)?,
        VimaTask::NovelNoun => novel_noun(&mut b)?,
        VimaTask::Twist => twist(&mut b)?,
        VimaTask::FollowOrder => follow_order(&mut b)?,
        VimaTask::SameShape | VimaTask::SameTexture => same_shape_or_texture(&mut b, spec.task)?,
        VimaTask::ManipulateOldNeighbor => manipulate_old_neighbor(&mut b)?,
        VimaTask::PickInOrderThenRestore => pick_in_order_then_restore(&mut b)?,
        VimaTask::FollowMotion => follow_motion(&mut b)?,
    };
    let scene =
        SceneSpec { background: Background::Wood, objects: b.objects, container: None, liquid_in: None, drops: 0, home: [0.22, 0.0, 0.22] };
    // The first watched goal of each stage must not hold before that stage is due.
    let stages = stages
        .into_iter()
        .map(|mut s| {
            s.watch.retain(|g| !matches!(g, Goal::At { object, placement, .. } if scene.objects[object.0 as usize].1 == *placement));
            s
        })
        .collect();
    Ok(VimaInstance { spec: spec.clone(), scene, prompt, stages, oracle_steps: steps })
}

/// What a task's builder returns: the prompt, the goal stages and the oracle's steps.
type Built = (MultiPrompt, Vec<Stage>, usize);

fn any(_: Shape, _: Colour) -> bool {
    true
}

/// "put {0} into {1}": an object into a base, both shown as crops.
fn visual_manipulation(b: &mut Builder) -> Result<Built, Retry> {
    let small = Size::Small;
    let (bs, bc) = b.draw(Role::Base, true, &any)?;
    let base = b.put(ObjectDesc::new(bs, bc, Size::Medium))?;
    let (ds, dc) = b.draw(Role::Dragged, true, &any)?;
    let d = b.put(ObjectDesc::new(ds, dc, small))?;
    let n = b.n_distract(1, 2);
    b.distractors(n, &|s, c| (s, c) != (ds, dc))?;
    let p = MultiPrompt::from_template("put {0} into {1}", &[Slot::Object(d), Slot::Object(base)]);
    Ok((p, vec![stage(vec![into(d, base, 0, 1)])], 1))
}

/// "put the red object in {0} into the green object": colours named, the scene shown.
fn scene_understanding(b: &mut Builder) -> Result<Built, Retry> {
    let small = Size::Small;
    let (bs, bc) = b.draw(Role::Base, true, &any)?;
    let base = b.put(ObjectDesc::new(bs, bc, Size::Medium))?;
    let (ds, dc) = b.draw(Role::Dragged, true, &|_, c| c != bc)?;
    let d = b.put(ObjectDesc::new(ds, dc, small))?;
    let n = b.n_distract(1, 2);
    b.distractors(n, &|_, c| c != bc && c != dc)?;
    let scene = b.arrangement(&[]);
    let t = format!("put the {dc} object in {{0}} into the {bc} object");
    let p = MultiPrompt::from_template(&t, &[Slot::Scene(scene)]);
    Ok((p, vec![stage(vec![into(d, base, 0, 1)])], 1))
}

/// "rotate {0} 120 degrees": one object turned in place.
fn rotate(b: &mut Builder) -> Result<Built, Retry> {
    let small = Size::Small;
    let (ds, dc) = b.draw(Role::Dragged, true, &not_round)?;
    let d = b.put(ObjectDesc::new(ds, dc, small))?;
    let n = b.n_distract(1, 2);
    b.distractors(n, &|s, c| (s, c) != (ds, dc))?;
    let deg = b.pick(&ANGLES);
    let mut target = b.placement(d);
    target.yaw += rad(deg);
    let p = MultiPrompt::from_template(&format!("rotate {{0}} {deg} degrees"), &[Slot::Object(d)]);
    Ok((p, vec![stage(vec![at(d, target)])], 1))
}

/// "rearrange to this {0}" (and, for the restoring task, back again): two or three objects moved.
fn rearrange(b: &mut Builder, task: VimaTask) -> Result<Built, Retry> {
    let small = Size::Small;
    let movers = if task == VimaTask::Rearrange { b.rng.random_range(2..=3) } else { 2 };
    let ids = b.distinct_dragged(movers)?;
    let mut still = Vec::new();
    for _ in 0..b.n_distract(1, 1) {
        let (s, c) = b.draw(Role::Dragged, false, &any)?;
        still.push(b.put(ObjectDesc::new(s, c, small))?);
    }
    let mut moved = Vec::new();
    for id in &ids {
        moved.push((*id, b.target(*id)?));
    }
    let scene = b.arrangement(&moved);
    let all: Vec<Goal> = (0..b.objects.len())
        .map(|i| {
            let id = ObjectId(i as u16);
            at(id, moved.iter().find(|(m, _)| *m == id).map(|(_, p)| *p).unwrap_or(b.placement(id)))
        })
        .collect();
    if task == VimaTask::Rearrange {
        let p = MultiPrompt::from_template("rearrange to this {0}", &[Slot::Scene(scene)]);
        Ok((p, vec![stage(all)], movers))
    } else {
        let back: Vec<Goal> = (0..b.objects.len()).map(|i| at(ObjectId(i as u16), b.placement(ObjectId(i as u16)))).collect();
        let p = MultiPrompt::from_template("rearrange objects to this setup {0} and then restore", &[Slot::Scene(scene)]);
        Ok((p, vec![stage(all), stage(back)], 2 * movers))
    }
}

/// "{0} is daxer than {1} put the daxer {2} into {3}": a made-up comparative (and, for
/// the noun task, a made-up noun) resolved by example.
fn novel_adjective(b: &mut Builder, task: VimaTask) -> Result<Built, Retry> {
    let (bs, bc) = b.draw(Role::Base, true, &any)?;
    let base = b.put(ObjectDesc::new(bs, bc, Size::Medium))?;
    // The object in two sizes; the cross is too wide for the gripper when large.
    let (ds, dc) = b.draw(Role::Dragged, true, &|s, _| s != Shape::Cross)?;
    let big = b.rng.random_bool(0.5);
    let small_one = b.put(ObjectDesc::new(ds, dc, Size::Small))?;
    let large_one = b.put(ObjectDesc::new(ds, dc, Size::Large))?;
    let target = if big { large_one } else { small_one };
    let (es, ec) = b.draw(Role::Dragged, true, &|s, _| s != ds)?;
    let (more, less) = (ObjectDesc::new(es, ec, Size::Large), ObjectDesc::new(es, ec, Size::Small));
    let (a, c) = if big { (more, less) } else { (less, more) };
    let n = b.n_distract(1, 1);
    b.distractors(n, &|s, _| s != ds)?;
    let adj = b.pick(&NOVEL_ADJECTIVES);
    let look = ObjectDesc::new(ds, dc, Size::Medium);
    let p = if task == VimaTask::NovelAdj {
        let t = format!("{{0}} is {adj} than {{1}} put the {adj} {{2}} into {{3}}");
        MultiPrompt::from_template(&t, &[Slot::Look(a), Slot::Look(c), Slot::Look(look), Slot::Object(base)])
    } else {
        let noun = b.pick(&NOVEL_NOUNS);
        let t = format!("this is a {noun} {{0}} {{1}} is {adj} than {{2}} put the {adj} {noun} into {{3}}");
        MultiPrompt::from_template(&t, &[Slot::Look(look), Slot::Look(a), Slot::Look(c), Slot::Object(base)])
    };
    Ok((p, vec![stage(vec![into(target, base, 0, 1)])], 1))
}

/// "this is a dax {0} this is a blicket {1} put the dax into the blicket": two made-up nouns.
fn novel_noun(b: &mut Builder) -> Result<Built, Retry> {
    let small = Size::Small;
    let (bs, bc) = b.draw(Role::Base, true, &any)?;
    let base = b.put(ObjectDesc::new(bs, bc, Size::Medium))?;
    let (ds, dc) = b.draw(Role::Dragged, true, &any)?;
    let d = b.put(ObjectDesc::new(ds, dc, small))?;
    let n = b.n_distract(1, 2);
    b.distractors(n, &|s, c| (s, c) != (ds, dc))?;
    let i = b.rng.random_range(0..NOVEL_NOUNS.len());
    let j = (i + b.rng.random_range(1..NOVEL_NOUNS.len())) % NOVEL_NOUNS.len();
    let (n1, n2) = (NOVEL_NOUNS[i], NOVEL_NOUNS[j]);
    let t = format!("this is a {n1} {{0}} this is a {n2} {{1}} put the {n1} into the {n2}");
    let p = MultiPrompt::from_template(&t, &[Slot::Look(b.desc(d).clone()), Slot::Look(b.desc(base).clone())]);
    Ok((p, vec![stage(vec![into(d, base, 0, 1)])], 1))
}

/// "twist is rotating an object by a fixed angle from {0} to {1} now twist all red objects":
/// the angle shown by example.
fn twist(b: &mut Builder) -> Result<Built, Retry> {
    let small = Size::Small;
    let (s0, colour) = b.draw(Role::Dragged, true, &not_round)?;
    let mut twisted = vec![b.put(ObjectDesc::new(s0, colour, small))?];
    if b.rng.random_bool(0.5) {
        if let Ok((s, c)) = b.draw(Role::Dragged, true, &|s, c| c == colour && s != s0 && symmetry(s).is_some()) {
            twisted.push(b.put(ObjectDesc::new(s, c, small))?);
        }
    }
    let n = b.n_distract(1, 2);
    b.distractors(n, &|_, c| c != colour)?;
    let deg = b.pick(&ANGLES);
    let (es, ec) = b.draw(Role::Dragged, true, &not_round)?;
    let example = ObjectDesc::new(es, ec, small);
    let from = Placement { x: 0.26, y: 0.0, yaw: b.rng.random_range(-1.0..1.0) };
    let to = Placement { yaw: from.yaw + rad(deg), ..from };
    let before = Arrangement { objects: vec![Shown { desc: example.clone(), placement: from }] };
    let after = Arrangement { objects: vec![Shown { desc: example, placement: to }] };
    let goals = twisted
        .iter()
        .map(|id| {
            let p = b.placement(*id);
            at(*id, Placement { yaw: p.yaw + rad(deg), ..p })
        })
        .collect();
    let t = format!("twist is rotating an object by a fixed angle from {{0}} to {{1}} now twist all {colour} objects");
    let p = MultiPrompt::from_template(&t, &[Slot::Scene(before), Slot::Scene(after)]);
    let n = twisted.len();
    Ok((p, vec![stage(goals)], n))
}

/// "put objects in this order {0} {1} …": one object moved at a time, scene by scene.
fn follow_order(b: &mut Builder) -> Result<Built, Retry> {
    let k = b.rng.random_range(2..=3);
    let ids = b.distinct_dragged(k)?;
    let n = b.n_distract(1, 1);
    b.distractors(n, &any)?;
    let mut moved = Vec::new();
    let mut slots = Vec::new();
    let mut stages = Vec::new();
    for id in &ids {
        let t = b.target(*id)?;
        moved.push((*id, t));
        slots.push(Slot::Scene(b.arrangement(&moved)));
        let goals = moved.iter().map(|(i, p)| at(*i, *p)).collect();
        stages.push(Stage { goals, watch: vec![at(*id, t)] });
    }
    let t = (0..k).map(|i| format!("{{{i}}}")).collect::<Vec<_>>().join(" ");
    let p = MultiPrompt::from_template(&format!("put objects in this order {t}"), &slots);
    Ok((p, stages, k))
}

/// "put all objects with the same shape (colour) as {0} into {1}": the two that match.
fn same_shape_or_texture(b: &mut Builder, task: VimaTask) -> Result<Built, Retry> {
    let small = Size::Small;
    let shape_task = task == VimaTask::SameShape;
    let (bs, bc) = b.draw(Role::Base, true, &any)?;
    let base = b.put(ObjectDesc::new(bs, bc, Size::Medium))?;
    let (s0, c0) = b.draw(Role::Dragged, true, &|_, c| shape_task || c != bc)?;
    let first = b.put(ObjectDesc::new(s0, c0, small))?;
    let same = move |s: Shape, c: Colour| if shape_task { s == s0 && c != c0 } else { c == c0 && s != s0 };
    let (s1, c1) = b.draw(Role::Dragged, true, &same)?;
    let second = b.put(ObjectDesc::new(s1, c1, small))?;
    let n = b.n_distract(1, 2);
    b.distractors(n, &|s, c| if shape_task { s != s0 } else { c != c0 })?;
    let (rs, rc) = b.draw(Role::Dragged, true, &|s, c| if shape_task { s == s0 } else { c == c0 })?;
    let look = ObjectDesc::new(rs, rc, Size::Medium);
    let t = if shape_task {
        "put all objects with the same shape as {0} into {1}"
    } else {
        "put all objects with the same colour as {0} into {1}"
    };
    let p = MultiPrompt::from_template(t, &[Slot::Look(look), Slot::Object(base)]);
    Ok((p, vec![stage(vec![into(first, base, 0, 2), into(second, base, 1, 2)])], 2))
}

/// "first put {0} into {1} then put the object that was previously at its north into the
/// same {1}".
fn manipulate_old_neighbor(b: &mut Builder) -> Result<Built, Retry> {
    let small = Size::Small;
    let (bs, bc) = b.draw(Role::Base, true, &any)?;
    let base = b.put(ObjectDesc::new(bs, bc, Size::Medium))?;
    let (ds, dc) = b.draw(Role::Dragged, true, &any)?;
    let d = b.put(ObjectDesc::new(ds, dc, small))?;
    let dirs: [(&str, [f32; 2]); 4] = [("north", [1.0, 0.0]), ("south", [-1.0, 0.0]), ("west", [0.0, 1.0]), ("east", [0.0, -1.0])];
    let (word, dir) = b.pick(&dirs);
    let (ns, nc) = b.draw(Role::Dragged, true, &|s, c| (s, c) != (ds, dc))?;
    let ndesc = ObjectDesc::new(ns, nc, small);
    let home = b.placement(d);
    let r = clearance_radius(ns, small) + clearance_radius(ds, small);
    // The neighbour: the nearest object in that direction.
    let in_dir = move |x: f32, y: f32| {
        let (dx, dy) = (x - home.x, y - home.y);
        let along = dx * dir[0] + dy * dir[1];
        let across = (dy * dir[0] - dx * dir[1]).abs();
        along > 0.0 && across < along
    };
    let near = move |x: f32, y: f32| {
        let (dx, dy) = (x - home.x, y - home.y);
        in_dir(x, y) && libm::sqrtf(dx * dx + dy * dy) < r + 0.03
    };
    let nb = b.put_where(ndesc, &near)?;
    for _ in 0..b.n_distract(1, 1) {
        let (s, c) = b.draw(Role::Dragged, false, &any)?;
        b.put_where(ObjectDesc::new(s, c, small), &move |x, y| !in_dir(x, y))?;
    }
    let t = format!("first put {{0}} into {{1}} then put the object that was previously at its {word} into the same {{1}}");
    let p = MultiPrompt::from_template(&t, &[Slot::Object(d), Slot::Object(base)]);
    let stages = vec![stage(vec![into(d, base, 0, 2)]), stage(vec![into(d, base, 0, 2), into(nb, base, 1, 2)])];
    Ok((p, stages, 2))
}

/// "put {0} into {1} then {2} finally restore it into its original position".
fn pick_in_order_then_restore(b: &mut Builder) -> Result<Built, Retry> {
    let small = Size::Small;
    let (b1s, b1c) = b.draw(Role::Base, true, &any)?;
    let b1 = b.put(ObjectDesc::new(b1s, b1c, Size::Medium))?;
    let (b2s, b2c) = b.draw(Role::Base, true, &|s, c| (s, c) != (b1s, b1c))?;
    let b2 = b.put(ObjectDesc::new(b2s, b2c, Size::Medium))?;
    let (ds, dc) = b.draw(Role::Dragged, true, &any)?;
    let d = b.put(ObjectDesc::new(ds, dc, small))?;
    let n = b.n_distract(1, 1);
    b.distractors(n, &|s, c| (s, c) != (ds, dc))?;
    let home = b.placement(d);
    let p = MultiPrompt::from_template(
        "put {0} into {1} then {2} finally restore it into its original position",
        &[Slot::Object(d), Slot::Object(b1), Slot::Object(b2)],
    );
    let (g1, g2, g3) = (into(d, b1, 0, 1), into(d, b2, 0, 1), at(d, home));
    let stages =
        vec![Stage { goals: vec![g1.clone()], watch: vec![g1] }, Stage { goals: vec![g2.clone()], watch: vec![g2] }, stage(vec![g3])];
    Ok((p, stages, 3))
}

/// "follow this motion for {0} {1} {2} …": one object through two or three poses.
fn follow_motion(b: &mut Builder) -> Result<Built, Retry> {
    let small = Size::Small;
    let (ds, dc) = b.draw(Role::Dragged, true, &any)?;
    let d = b.put(ObjectDesc::new(ds, dc, small))?;
    let n = b.n_distract(1, 2);
    b.distractors(n, &|s, c| (s, c) != (ds, dc))?;
    let k = b.rng.random_range(2..=3);
    let mut slots = vec![Slot::Object(d)];
    let mut stages = Vec::new();
    let yaw = b.placement(d).yaw;
    for _ in 0..k {
        let t = Placement { yaw, ..b.target(d)? };
        slots.push(Slot::Scene(b.arrangement(&[(d, t)])));
        stages.push(Stage { goals: vec![at(d, t)], watch: vec![at(d, t)] });
    }
    let t = (1..=k).map(|i| format!("{{{i}}}")).collect::<Vec<_>>().join(" ");
    let p = MultiPrompt::from_template(&format!("follow this motion for {{0}} {t}"), &slots);
    Ok((p, stages, k))
}
