//! The scripted expert: solves every variant through the same 25 Hz chunked
//! interface a policy uses, and labels every action with the active subtask.
//!
//! At each query it reads the true world state, turns the active subtask into
//! waypoints for the tool centre point (approach, grasp, carry, release; arcs about
//! the lid hinge), and emits one chunk of pose deltas that follows them at bounded
//! speed. When a subtask's waypoints run out it checks the subtask's predicate and
//! moves on, or retries it from the new state.
use crate::prelude::*;
use crate::robot::chunk::{action_between, Action, ActionChunk, EePose, CHUNK_LEN, POLICY_HZ};
use crate::sim::object::{ObjectId, Shape};
use crate::sim::predicates as pred;
use crate::sim::tasks::{Subtask, SubtaskKind, Task};
use crate::sim::world::{down_rotation, World, HANDLE_INSET, HANDLE_RISE};
use alloc::collections::VecDeque;
use nalgebra as na;
use rapier3d::prelude::*;

/// Tool speed when moving freely, m/s.
pub(crate) const FAST: f64 = 0.25;
/// Tool speed near objects, m/s.
pub(crate) const SLOW: f64 = 0.10;
/// Tool rotation speed, rad/s.
pub(crate) const TURN: f64 = 2.0;
/// TCP height while carrying, metres.
pub(crate) const CARRY_Z: f64 = 0.20;
/// Attempts per subtask before the expert gives up on it.
const MAX_TRIES: u32 = 3;
/// Gripper commands.
pub(crate) const OPEN: f32 = 0.0;
pub(crate) const CLOSED: f32 = 1.0;

/// A target for the tool centre point.
#[derive(Clone, Copy, Debug)]
pub(crate) struct Waypoint {
    pub(crate) pose: EePose,
    pub(crate) gripper: f32,
    /// Actions to wait once the pose is reached.
    pub(crate) hold: u32,
    pub(crate) speed: f64,
    /// Rotation speed, rad/s.
    pub(crate) turn: f64,
}

/// The label of one action of a demonstration.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct StepLabel {
    /// Index of the subtask in the plan.
    pub index: usize,
    pub subtask: Subtask,
}

/// The scripted expert for one episode.
pub struct Expert {
    task: Task,
    plan: Vec<Subtask>,
    current: usize,
    tries: u32,
    queue: VecDeque<Waypoint>,
    held: u32,
    /// The queue ran out: check the subtask at the next query.
    pending_check: bool,
    /// Subtasks the expert gave up on.
    pub failed: Vec<usize>,
}

impl Expert {
    /// Plans the subtask sequence from the world's initial state.
    pub fn new(task: &Task, world: &World) -> Expert {
        Expert {
            task: task.clone(),
            plan: task.plan(world),
            current: 0,
            tries: 0,
            queue: VecDeque::new(),
            held: 0,
            pending_check: false,
            failed: Vec::new(),
        }
    }

    /// Plans from any state a policy can reach: the subtask sequence that the state calls
    /// for, without the leading subtasks whose effect already holds (the lid already open, the
    /// block already stacked). Each subtask's waypoints start from the state as it is (the
    /// object in hand is lifted, not grasped again; a lid in hand swings on from its angle).
    pub fn from_state(task: &Task, world: &World) -> Expert {
        let mut plan = task.plan(world);
        let done = plan.iter().take_while(|s| task.subtask_done(world, s)).count();
        // The last subtask stays, so that a finished task is held rather than re-planned empty.
        plan.drain(..done.min(plan.len().saturating_sub(1)));
        Expert { plan, ..Expert::new(task, world) }
    }

    /// The subtask sequence planned from the initial state.
    pub fn plan(&self) -> &[Subtask] {
        &self.plan
    }

    /// True when every subtask has been attempted.
    pub fn done(&self) -> bool {
        self.current >= self.plan.len()
    }

    /// The next chunk of actions and the subtask label of each, or `None` once the
    /// plan is finished.
    pub fn act(&mut self, world: &World) -> Option<(ActionChunk, Vec<StepLabel>)> {
        if self.pending_check {
            self.pending_check = false;
            let s = &self.plan[self.current];
            if self.task.subtask_done(world, s) || self.tries + 1 >= MAX_TRIES {
                if !self.task.subtask_done(world, s) {
                    self.failed.push(self.current);
                }
                self.current += 1;
                self.tries = 0;
            } else {
                self.tries += 1;
            }
        }
        if self.done() {
            return None;
        }
        if self.queue.is_empty() {
            let s = self.plan[self.current].clone();
            self.queue = self.waypoints(world, &s);
            self.held = 0;
        }
        let label = StepLabel { index: self.current, subtask: self.plan[self.current].clone() };
        let actions = follow(&mut self.queue, &mut self.held, world.commanded(), world.gripper().command);
        if self.queue.is_empty() {
            self.pending_check = true;
        }
        let chunk = ActionChunk::new(actions).ok()?;
        Some((chunk, vec![label; CHUNK_LEN]))
    }

    fn waypoints(&self, w: &World, s: &Subtask) -> VecDeque<Waypoint> {
        let mut q = VecDeque::new();
        match s.kind {
            SubtaskKind::OpenLid => self.lid_arc(w, &mut q, true),
            SubtaskKind::CloseLid => self.lid_arc(w, &mut q, false),
            SubtaskKind::Stack { top, bottom } => {
                let offset = pick(w, &mut q, top);
                let (xy, top_z) = top_of(w, bottom);
                // Turn the held object to line its faces up with the object below.
                let grip = grasp_yaw(w, top);
                let rel = yaw_of(&w.pose(top)) as f64 - grip;
                let want = yaw_of(&w.pose(bottom)) as f64 - rel;
                let quarter = core::f64::consts::FRAC_PI_2;
                let k = libm::round((grip - want) / quarter);
                let yaw = want + k * quarter;
                if let Some(last) = q.back_mut() {
                    last.pose.rot = down_rotation(yaw);
                }
                release(&mut q, xy, top_z + offset + 0.008, 0.0);
            }
            SubtaskKind::Place { object } => {
                let offset = pick(w, &mut q, object);
                if let Some(xy) = drop_point(&self.task, w, object) {
                    release(&mut q, xy, 0.006 + offset + 0.01, 0.0);
                }
            }
            SubtaskKind::PlaceStack { bottom, .. } => {
                let offset = pick_stack(w, &mut q, bottom);
                if let Some(c) = self.task.container {
                    let (xy, _) = centre_of(w, c);
                    release(&mut q, xy, 0.006 + offset + 0.008, 0.04);
                }
            }
            SubtaskKind::Pour { from, to } => pour(w, &mut q, from, to),
        }
        q
    }

    /// Grasp the lid and swing it about its hinge: open from the handle (closed lid),
    /// close from the front edge (open lid); let go past the balance point so that
    /// gravity finishes the swing.
    fn lid_arc(&self, w: &World, q: &mut VecDeque<Waypoint>, open: bool) {
        let Some(parts) = w.container() else { return };
        let cpose = w.pose(parts.container);
        let lid = w.desc(parts.lid).dims.half;
        let hinge = Vec3::from_array(parts.hinge_local);
        let angle = w.lid_angle().unwrap_or(0.0);
        // Grasp point in the lid frame.
        let grasp_local =
            if open { Vec3::new(-lid[0] + HANDLE_INSET, 0.0, lid[2] + HANDLE_RISE) } else { Vec3::new(-lid[0] + 0.008, 0.0, 0.0) };
        let rel = grasp_local - Vec3::new(lid[0], 0.0, -lid[2]);
        let at = |phi: f32| -> na::Vector3<f64> {
            let p = cpose * (hinge + Rotation::from_rotation_y(phi) * rel);
            na::Vector3::new(p.x as f64, p.y as f64, p.z as f64)
        };
        // Fingers apart along the container's x axis (across the handle bar / plate).
        let cyaw = yaw_of(&cpose) as f64;
        let yaw = wrap_half_turn(cyaw + core::f64::consts::FRAC_PI_2);
        let rot = down_rotation(yaw);
        let start = at(angle);
        let z_up = na::Vector3::new(0.0, 0.0, 0.07);
        // The fingers come down wide open: the expert commands the gripper open or closed, nothing
        // between, so that a policy's binary gripper (`features::GRIPPER_THRESHOLD`) can copy it.
        if w.grasped() != Some(parts.lid) {
            q.push_back(wp(start + z_up, rot, OPEN, 0, FAST));
            q.push_back(wp(start, rot, OPEN, 2, SLOW));
            q.push_back(wp(start, rot, CLOSED, 8, SLOW));
        }
        let (from, to) = if open { (angle, 1.80f32) } else { (angle, 1.05f32) };
        let n = 10;
        for k in 1..=n {
            let phi = from + (to - from) * k as f32 / n as f32;
            q.push_back(wp(at(phi), rot, CLOSED, 0, SLOW * 1.2));
        }
        let last = at(to);
        q.push_back(wp(last, rot, OPEN, 4, SLOW));
        // Retreat upwards and towards the container's front, clear of the swing.
        let front = cpose * Vec3::new(-lid[0], 0.0, 0.0) - cpose.translation;
        let away = na::Vector3::new(front.x as f64, front.y as f64, 0.0).normalize() * 0.05;
        q.push_back(wp(last + na::Vector3::new(0.0, 0.0, 0.06), rot, OPEN, 0, FAST));
        q.push_back(wp(last + na::Vector3::new(0.0, 0.0, 0.06) + away, rot, OPEN, 20, FAST));
    }
}

/// One chunk of [`CHUNK_LEN`] actions that follows the waypoints from `pose` at their speeds,
/// popping each once reached and held for its `hold` actions (`held` counts them across chunks).
pub(crate) fn follow(queue: &mut VecDeque<Waypoint>, held: &mut u32, mut pose: EePose, mut gripper: f32) -> Vec<Action> {
    let mut actions = Vec::with_capacity(CHUNK_LEN);
    let dt = 1.0 / POLICY_HZ;
    for _ in 0..CHUNK_LEN {
        let next = match queue.front().copied() {
            Some(wp) => {
                let (p, reached) = step_towards(&pose, &wp.pose, wp.speed * dt, wp.turn * dt);
                gripper = wp.gripper;
                if reached {
                    if *held >= wp.hold {
                        queue.pop_front();
                        *held = 0;
                    } else {
                        *held += 1;
                    }
                }
                p
            }
            None => pose,
        };
        actions.push(action_between(&pose, &next, gripper));
        pose = next;
    }
    actions
}

pub(crate) fn wp(pos: na::Vector3<f64>, rot: na::UnitQuaternion<f64>, gripper: f32, hold: u32, speed: f64) -> Waypoint {
    Waypoint { pose: EePose { pos, rot }, gripper, hold, speed, turn: TURN }
}

/// The tool pointing straight down at the heading of `rot` (its fingers' x axis seen from
/// above; the y axis where x points nearly straight up or down).
pub(crate) fn upright(rot: &na::UnitQuaternion<f64>) -> na::UnitQuaternion<f64> {
    let x = rot * na::Vector3::x();
    let yaw = if libm::hypot(x.x, x.y) > 0.3 {
        libm::atan2(x.y, x.x)
    } else {
        // down_rotation(yaw) takes y to (sin yaw, -cos yaw, 0).
        let y = rot * na::Vector3::y();
        libm::atan2(y.x, -y.y)
    };
    down_rotation(yaw)
}

/// Heading of a pose about world z.
pub(crate) fn yaw_of(p: &Pose) -> f32 {
    let x = p.rotation * Vec3::X;
    libm::atan2f(x.y, x.x)
}

/// An angle brought into (−π/2, π/2] (the gripper is symmetric under a half turn).
pub(crate) fn wrap_half_turn(mut a: f64) -> f64 {
    let pi = core::f64::consts::PI;
    while a > pi / 2.0 {
        a -= pi;
    }
    while a <= -pi / 2.0 {
        a += pi;
    }
    a
}

/// Of the headings `a + kπ` (they grip alike), the one nearest `reference`.
pub(crate) fn nearest_half_turn(a: f64, reference: f64) -> f64 {
    reference + wrap_half_turn(a - reference)
}

/// Gripper heading for grasping an object across its narrow side.
fn grasp_yaw(w: &World, obj: ObjectId) -> f64 {
    let yaw = yaw_of(&w.pose(obj)) as f64;
    match w.desc(obj).shape {
        Shape::Cube => {
            let mut a = wrap_half_turn(yaw);
            let q = core::f64::consts::FRAC_PI_4;
            if a > q {
                a -= 2.0 * q;
            } else if a < -q {
                a += 2.0 * q;
            }
            a
        }
        Shape::Brick => wrap_half_turn(yaw),
        _ => 0.0,
    }
}

/// TCP height above an object's base for grasping it.
fn grasp_height(w: &World, obj: ObjectId) -> f64 {
    let d = w.desc(obj);
    let h = d.dims.height() as f64;
    match d.shape {
        Shape::Cup => h - 0.022,
        _ => (h / 2.0).max(0.016),
    }
}

/// Slot centres of the container, in its frame (x towards the hinge), metres: where a task that
/// puts several objects in lets go of each.
const SLOTS: [[f64; 2]; 4] = [[-0.035, -0.032], [-0.035, 0.032], [0.035, -0.032], [0.035, 0.032]];

/// Where an object put into the container is let go: the container's centre where the task
/// puts one object in (the suite's Place), else the slot ([`SLOTS`]) farthest from every
/// other object already in it (the first such slot on a tie).
fn drop_point(task: &Task, w: &World, object: ObjectId) -> Option<na::Vector2<f64>> {
    let c = task.container?;
    let (centre, _) = centre_of(w, c);
    if task.placed.len() <= 1 {
        return Some(centre);
    }
    let yaw = yaw_of(&w.pose(c)) as f64;
    let (sin, cos) = (libm::sin(yaw), libm::cos(yaw));
    let inside: Vec<na::Vector2<f64>> =
        task.placed.iter().filter(|o| **o != object && pred::in_container(w, **o)).map(|o| centre_of(w, *o).0).collect();
    let clearance = |xy: &na::Vector2<f64>| inside.iter().map(|p| (p - xy).norm()).fold(f64::INFINITY, f64::min);
    let mut best: Option<(f64, na::Vector2<f64>)> = None;
    for [sx, sy] in SLOTS {
        let xy = centre + na::Vector2::new(cos * sx - sin * sy, sin * sx + cos * sy);
        let room = clearance(&xy);
        if best.is_none_or(|(b, _)| room > b + 1e-9) {
            best = Some((room, xy));
        }
    }
    best.map(|(_, xy)| xy)
}

fn centre_of(w: &World, obj: ObjectId) -> (na::Vector2<f64>, f64) {
    let p = w.pose(obj).translation;
    (na::Vector2::new(p.x as f64, p.y as f64), p.z as f64)
}

/// Centre and height of an object's top face (the closed lid's, for the container).
fn top_of(w: &World, obj: ObjectId) -> (na::Vector2<f64>, f64) {
    let (xy, z) = centre_of(w, obj);
    let d = w.desc(obj);
    let mut top = z + d.dims.height() as f64;
    if d.shape == Shape::Container {
        if let Some(parts) = w.container() {
            top += w.desc(parts.lid).dims.height() as f64;
        }
    }
    (xy, top)
}

/// Approach, grasp and lift an object; returns the TCP height above its base.
fn pick(w: &World, q: &mut VecDeque<Waypoint>, obj: ObjectId) -> f64 {
    let offset = grasp_height(w, obj);
    pick_at(w, q, obj, offset, None);
    offset
}

/// Grasp the bottom object of a stack high enough that the palm clears the top one.
fn pick_stack(w: &World, q: &mut VecDeque<Waypoint>, bottom: ObjectId) -> f64 {
    let h = w.desc(bottom).dims.height() as f64;
    let offset = (h - 0.012).max(0.016);
    pick_at(w, q, bottom, offset, None);
    offset
}

/// Approach, grasp and lift at `offset` above the object's base, with the gripper
/// heading `yaw` (or the one that suits the object's shape).
fn pick_at(w: &World, q: &mut VecDeque<Waypoint>, obj: ObjectId, offset: f64, yaw: Option<f64>) {
    let (xy, z) = centre_of(w, obj);
    let rot = down_rotation(yaw.unwrap_or_else(|| grasp_yaw(w, obj)));
    if w.grasped() == Some(obj) {
        // Retrying with the object still in hand: just lift it, the tool brought upright at its
        // heading (a policy may have turned it; the carry and the release keep this rotation).
        let p = w.commanded().pos;
        q.push_back(wp(na::Vector3::new(p.x, p.y, CARRY_Z), upright(&w.commanded().rot), CLOSED, 0, SLOW));
        return;
    }
    if w.grasped().is_some() {
        // Holding something else: put it down where it is first.
        q.push_back(wp(w.commanded().pos, w.commanded().rot, OPEN, 6, SLOW));
    }
    let grasp = na::Vector3::new(xy.x, xy.y, z + offset);
    let above = na::Vector3::new(xy.x, xy.y, (z + offset + 0.09).max(CARRY_Z - 0.04));
    q.push_back(wp(above, rot, OPEN, 0, FAST));
    q.push_back(wp(grasp, rot, OPEN, 1, SLOW));
    q.push_back(wp(grasp, rot, CLOSED, 8, SLOW));
    q.push_back(wp(na::Vector3::new(xy.x, xy.y, CARRY_Z), rot, CLOSED, 0, SLOW));
}

/// Carry the held object above `xy`, lower it until the TCP is at `z`, let go and rise.
fn release(q: &mut VecDeque<Waypoint>, xy: na::Vector2<f64>, z: f64, settle: f64) {
    let rot = q.back().map(|w| w.pose.rot).unwrap_or_else(|| down_rotation(0.0));
    q.push_back(wp(na::Vector3::new(xy.x, xy.y, CARRY_Z), rot, CLOSED, 2, FAST));
    q.push_back(wp(na::Vector3::new(xy.x, xy.y, z + settle), rot, CLOSED, 0, SLOW));
    if settle > 0.0 {
        q.push_back(wp(na::Vector3::new(xy.x, xy.y, z), rot, CLOSED, 2, SLOW * 0.5));
    }
    q.push_back(wp(na::Vector3::new(xy.x, xy.y, z), rot, OPEN, 6, SLOW));
    q.push_back(wp(na::Vector3::new(xy.x, xy.y, CARRY_Z), rot, OPEN, 4, SLOW));
}

/// Grasp the cup with the fingers across the pouring direction (so that the liquid
/// runs over the rim, not over a finger), carry it next to the target and tilt it about the
/// horizontal axis across the pouring direction, pivoting about the cup's lip so that the lip
/// stays above the target; wait for the liquid to run out; tilt back.
fn pour(w: &World, q: &mut VecDeque<Waypoint>, from: ObjectId, to: ObjectId) {
    let (dst, _) = centre_of(w, to);
    let radial = na::Vector3::new(dst.x, dst.y, 0.0);
    let radial = if radial.norm() > 1e-6 { radial.normalize() } else { na::Vector3::x() };
    let tangent = na::Vector3::z().cross(&radial);
    // One pouring direction wherever the arm can take it, so that the tilt is a function of the
    // target's place a policy can learn: across the radial direction (the target's left, seen
    // from the base). A choice led by reachability (away from the base where possible, as
    // before) gave three directions in similar shares, which a regressed chunk averages to no tilt.
    let dirs = [tangent, -tangent, radial, -radial];
    // The gripper's heading for a direction: of the two a half turn apart (they grip alike), the
    // one nearest a quarter turn left of the target's azimuth, so that the turn before the grasp
    // is a smooth function of where the target is. Brought into (−π/2, π/2] instead, the
    // across-radial heading of a target straight ahead sits on the wrap and the turn flips
    // between +1.3 and −1.3 rad from one scene to the next: a policy learns neither.
    let reference = libm::atan2(radial.y, radial.x) + core::f64::consts::FRAC_PI_2 - 0.1;
    let heading = |d: &na::Vector3<f64>| nearest_half_turn(libm::atan2(d.y, d.x), reference);
    if w.grasped() == Some(from) {
        // Already in hand (a state a policy reached, maybe tipped): no lift and no re-grasp;
        // the pour goes on from the waypoint of its path (in any direction) nearest the tool,
        // the gripper keeping the heading it holds the cup at (up to the half turn).
        let x = w.commanded().rot * na::Vector3::x();
        let now = libm::atan2(x.y, x.x);
        let mut best: Option<(f64, VecDeque<Waypoint>)> = None;
        for d in dirs {
            let yaw = nearest_half_turn(libm::atan2(d.y, d.x), now);
            let mut path = VecDeque::new();
            path.push_back(wp(w.commanded().pos, down_rotation(yaw), CLOSED, 0, SLOW));
            pour_along(w, &mut path, from, to, d);
            path.pop_front();
            for (k, p) in path.iter().enumerate() {
                let cost = (p.pose.pos - w.commanded().pos).norm() + 0.05 * (p.pose.rot * w.commanded().rot.inverse()).angle();
                if best.as_ref().is_none_or(|(c, _)| cost < *c) {
                    best = Some((cost, path.iter().skip(k).copied().collect()));
                }
            }
        }
        if let Some((_, rest)) = best {
            q.extend(rest);
        }
        return;
    }
    // The first direction of `dirs` the arm can follow.
    for d in dirs {
        let mut trial = q.clone();
        pick_at(w, &mut trial, from, grasp_height(w, from), Some(heading(&d)));
        pour_along(w, &mut trial, from, to, d);
        if reachable(w, &trial) {
            *q = trial;
            return;
        }
    }
    pick_at(w, q, from, grasp_height(w, from), Some(heading(&tangent)));
    pour_along(w, q, from, to, tangent);
}

/// Whether the arm can follow the waypoints from its current joints without leaving
/// its IK branch (checked every 2 cm / 0.1 rad).
pub(crate) fn reachable(w: &World, q: &VecDeque<Waypoint>) -> bool {
    let mut joints = w.arm().joints;
    let mut pose = w.commanded();
    for wp in q {
        loop {
            let (next, reached) = step_towards(&pose, &wp.pose, 0.02, 0.1);
            match w.arm().same_branch_ik(&next, &joints) {
                Some(j) => joints = j,
                None => return false,
            }
            pose = next;
            if reached {
                break;
            }
        }
    }
    true
}

fn pour_along(w: &World, q: &mut VecDeque<Waypoint>, from: ObjectId, to: ObjectId, d: na::Vector3<f64>) {
    let (dst, _) = centre_of(w, to);
    let (_, top) = top_of(w, to);
    let rot = q.back().map(|w| w.pose.rot).unwrap_or_else(|| down_rotation(0.0));
    let desc = w.desc(from);
    let (r, h) = (desc.dims.half[0] as f64, desc.dims.height() as f64);
    let offset = grasp_height(w, from);
    // Lip relative to the TCP in the upright cup, and where the lip should hang.
    let lip = d * r + na::Vector3::z() * (h - offset);
    let lip_at = |z: f64| na::Vector3::new(dst.x, dst.y, z) - d * POUR_BACK;
    let axis = na::Unit::new_normalize(na::Vector3::z().cross(&d));
    let tilted = |a: f64, z: f64| {
        let t = na::UnitQuaternion::from_axis_angle(&axis, a);
        EePose { pos: lip_at(z) - t * lip, rot: t * rot }
    };
    // Upright, the whole cup clears the target's rim; from PRE_TILT on only the lip is low.
    let (high, low) = (top + h + 0.015, top + POUR_CLEARANCE);
    let upright = tilted(0.0, high);
    q.push_back(Waypoint {
        pose: EePose { pos: upright.pos + na::Vector3::z() * 0.03, ..upright },
        gripper: CLOSED,
        hold: 0,
        speed: FAST,
        turn: TURN,
    });
    q.push_back(Waypoint { pose: upright, gripper: CLOSED, hold: 2, speed: SLOW, turn: TURN });
    q.push_back(Waypoint { pose: tilted(PRE_TILT, high), gripper: CLOSED, hold: 0, speed: SLOW, turn: POUR_TURN });
    let steps = 6;
    for k in 1..=steps {
        let f = k as f64 / steps as f64;
        let pose = tilted(PRE_TILT + (POUR_TILT - PRE_TILT) * f, high + (low - high) * f);
        q.push_back(Waypoint { pose, gripper: CLOSED, hold: if k == steps { 40 } else { 0 }, speed: SLOW, turn: POUR_TURN });
    }
    q.push_back(Waypoint { pose: tilted(PRE_TILT, high), gripper: CLOSED, hold: 0, speed: SLOW, turn: POUR_TURN });
    q.push_back(Waypoint { pose: upright, gripper: CLOSED, hold: 4, speed: SLOW, turn: TURN });
}

/// Tilting speed while pouring, rad/s.
const POUR_TURN: f64 = 0.9;
/// Tilt reached before the lip is lowered towards the rim, radians.
const PRE_TILT: f64 = 0.7;
/// How far short of the target centre the lip hangs, metres.
const POUR_BACK: f64 = 0.015;
/// Height of the lip above the target's rim, metres.
const POUR_CLEARANCE: f64 = 0.022;
/// Final tilt of the cup, radians.
const POUR_TILT: f64 = 2.0;

/// One bounded step from `from` towards `to`; also says whether `to` was reached.
fn step_towards(from: &EePose, to: &EePose, max_dist: f64, max_angle: f64) -> (EePose, bool) {
    let dp = to.pos - from.pos;
    let dist = dp.norm();
    let rel = to.rot * from.rot.inverse();
    let angle = rel.angle();
    let frac_p = if dist > max_dist { max_dist / dist } else { 1.0 };
    let frac_r = if angle > max_angle { max_angle / angle } else { 1.0 };
    let frac = frac_p.min(frac_r);
    if frac >= 1.0 {
        return (*to, true);
    }
    let pos = from.pos + dp * frac;
    let rot = from.rot.slerp(&to.rot, frac);
    (EePose { pos, rot }, false)
}

/// How far (metres, radians) the arm may be from where the labeller's last chunk would have
/// taken it before [`Relabeller`] re-plans.
const REPLAN_POS: f64 = 0.015;
const REPLAN_ROT: f64 = 0.15;

/// The expert as the corrective labeller of states a learned policy visits (DAgger): at each
/// query it returns the chunk the expert would execute from that exact world state, and its
/// subtask. While the policy follows what the expert would have done (the arm within
/// 1.5 cm / 0.15 rad of where the expert's last chunk led, the same object in hand) the expert
/// keeps its plan and its waypoints, holds included; otherwise it re-plans from the state
/// ([`Expert::from_state`]).
pub struct Relabeller {
    task: Task,
    expert: Expert,
    /// Where the last chunk would have taken the tool, and what should be held after it
    /// (unknown after a chunk that opens or closes the gripper).
    expected: Option<(EePose, Option<Option<ObjectId>>)>,
    /// Re-plans so far.
    pub replans: u32,
}

impl Relabeller {
    pub fn new(task: &Task, world: &World) -> Relabeller {
        Relabeller { task: task.clone(), expert: Expert::from_state(task, world), expected: None, replans: 0 }
    }

    /// The expert's chunk from this state and the subtask it belongs to; once the plan is
    /// finished, holding still (the gripper as it is) under the plan's last subtask.
    pub fn label(&mut self, world: &World) -> (ActionChunk, Subtask) {
        if let Some((pose, held)) = self.expected {
            let dp = (world.commanded().pos - pose.pos).norm();
            let dr = (world.commanded().rot * pose.rot.inverse()).angle();
            if dp > REPLAN_POS || dr > REPLAN_ROT || held.is_some_and(|h| h != world.grasped()) {
                self.expert = Expert::from_state(&self.task, world);
                self.replans += 1;
            }
        }
        let fallback = || {
            let hold = vec![Action { dpos: [0.0; 3], drot: [0.0; 3], gripper: world.gripper().command }; CHUNK_LEN];
            ActionChunk::new(hold).expect("a chunk of CHUNK_LEN actions")
        };
        let (chunk, subtask) = match self.expert.act(world) {
            Some((chunk, labels)) => (chunk, labels[0].subtask.clone()),
            None => {
                let last = self.expert.plan.last().cloned().or_else(|| self.task.full_plan().last().cloned());
                (fallback(), last.expect("every task has a subtask"))
            }
        };
        let end = chunk.actions().iter().fold(world.commanded(), |p, a| p.apply(a));
        let closes = chunk.actions().iter().any(|a| (a.gripper - world.gripper().command).abs() > 1e-3);
        // A chunk that opens or closes the gripper may change what is held.
        self.expected = Some((end, (!closes).then_some(world.grasped())));
        (chunk, subtask)
    }
}
