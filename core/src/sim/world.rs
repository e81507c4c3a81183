//! The physical tabletop: a table, the objects on it, a container with a hinged lid,
//! liquid drops, and a UR3 arm with a parallel gripper, stepped by rapier.
//!
//! Frames: world z is up, metres, the table top is z = 0 and the arm's base sits at
//! the origin. The gripper frame has its origin at the tool centre point (between
//! the finger pads), z along the approach direction and the fingers apart along y.
use crate::prelude::*;
use crate::robot::chunk::{EePose, Setpoint};
use crate::robot::ur3::{Joints, Ur3};
use crate::sim::object::{Colour, Dimensions, ObjectDesc, ObjectId, Shape, Size};
use nalgebra as na;
use rapier3d::prelude::*;
use serde::{Deserialize, Serialize};

use crate::robot::chunk::CONTROL_HZ;
use crate::robot::tool::{flange_of_tcp, tcp_of_flange, GRIPPER_MAX_WIDTH, TOOL_LENGTH};
/// Contact solver iterations per physics step.
const SOLVER_ITERATIONS: usize = 2;
/// Physics steps per control tick.
pub const PHYSICS_SUBSTEPS: usize = 2;
/// Finger speed, metres per second of width change.
pub const GRIPPER_SPEED: f32 = 0.2;
/// Hinge angle of a fully open lid, radians.
pub const LID_MAX_ANGLE: f32 = 1.95;
/// Height of the lid handle's bar centre above the lid's top face, metres.
pub const HANDLE_RISE: f32 = 0.026;
/// Distance of the handle from the lid's front edge, metres.
pub const HANDLE_INSET: f32 = 0.022;
/// Half thickness of a cup's wall, metres.
const CUP_WALL: f32 = 0.0045;
/// Wall thickness of a [`Shape::Frame`], metres.
pub const FRAME_WALL: f32 = 0.008;
/// Radius of one liquid drop, metres.
pub const DROP_RADIUS: f32 = 0.0055;

/// Finger pad half extents in the gripper frame (x: pad width, y: thickness, z: length).
pub(crate) const FINGER_HALF: [f32; 3] = [0.011, 0.005, 0.03];
/// Finger pad centre along the gripper z axis (the pads end 13 mm past the TCP).
pub(crate) const FINGER_Z: f32 = -0.017;
/// Palm half extents and centre along gripper z.
pub(crate) const PALM_HALF: [f32; 3] = [0.02, 0.055, 0.012];
pub(crate) const PALM_Z: f32 = -0.059;

/// The two tabletop backgrounds of the paper's evaluation: each has its own table
/// colour and its own set of distractor objects.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Background {
    /// Light wooden table; distractors are bricks.
    Wood,
    /// Dark grey mat; distractors are cylinders.
    Mat,
}

impl Background {
    pub const ALL: [Background; 2] = [Background::Wood, Background::Mat];
    /// Table colour in pictures.
    pub fn table_rgb(self) -> [u8; 3] {
        match self {
            Background::Wood => [205, 170, 125],
            Background::Mat => [72, 78, 86],
        }
    }
    /// Shape of this background's distractor objects.
    pub fn distractor_shape(self) -> Shape {
        match self {
            Background::Wood => Shape::Brick,
            Background::Mat => Shape::Cylinder,
        }
    }
    pub fn name(self) -> &'static str {
        match self {
            Background::Wood => "wood",
            Background::Mat => "mat",
        }
    }
}

/// Where an object starts: table position and heading.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Placement {
    pub x: f32,
    pub y: f32,
    pub yaw: f32,
}

/// One object of a scene, with its rigid body.
#[derive(Clone, Debug)]
pub struct Body {
    pub desc: ObjectDesc,
    pub handle: RigidBodyHandle,
}

/// The container, its lid and the hinge between them.
#[derive(Clone, Copy, Debug)]
pub struct ContainerParts {
    pub container: ObjectId,
    pub lid: ObjectId,
    pub hinge: ImpulseJointHandle,
    /// Hinge axis point and direction in the container's frame.
    pub hinge_local: [f32; 3],
}

/// What the gripper is holding.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Grasp {
    /// A rigid object carried with a fixed relative pose.
    Rigid { object: ObjectId, rel: Pose },
    /// The lid: the grasp drives the hinge angle.
    Lid { object: ObjectId, handle_local: Vec3 },
}

impl Grasp {
    pub fn object(&self) -> ObjectId {
        match *self {
            Grasp::Rigid { object, .. } | Grasp::Lid { object, .. } => object,
        }
    }
}

/// The UR3 arm's state.
#[derive(Clone, Debug)]
pub struct Arm {
    pub kin: Ur3,
    pub joints: Joints,
    /// Ticks at which the commanded pose had no IK solution (the arm held still).
    pub ik_failures: u32,
}

impl Arm {
    /// Tool centre point of the current joints, in the world.
    pub fn tcp(&self) -> EePose {
        EePose::from_isometry(&tcp_of_flange(&self.kin.fk(&self.joints)))
    }

    /// The IK solution for a TCP pose nearest `from`, if it lies on the same branch (no
    /// joint further than [`crate::robot::exec::MAX_BRANCH_JUMP`]). A nearest solution far away means another
    /// branch: the arm holds still rather than swing through the workspace.
    pub fn same_branch_ik(&self, tcp: &EePose, from: &Joints) -> Option<Joints> {
        crate::robot::exec::ChunkExecutor::same_branch_ik(&self.kin, TOOL_LENGTH, tcp, from)
    }
}

/// The parallel gripper.
#[derive(Clone, Debug)]
pub struct Gripper {
    pub body: RigidBodyHandle,
    pub palm: ColliderHandle,
    pub fingers: [ColliderHandle; 2],
    /// Distance between the finger pads, metres.
    pub width: f32,
    /// Last gripper command in [0, 1] (1 = closed).
    pub command: f32,
    pub grasp: Option<Grasp>,
}

/// What the scene is built from (the output of a task's sampler).
#[derive(Clone, Debug)]
pub struct SceneSpec {
    pub background: Background,
    /// Graspable objects and cups with their placements.
    pub objects: Vec<(ObjectDesc, Placement)>,
    /// The container's placement and whether its lid starts open.
    pub container: Option<(Placement, bool)>,
    /// Fill this cup (index into `objects`) with liquid drops.
    pub liquid_in: Option<usize>,
    /// Number of liquid drops.
    pub drops: usize,
    /// Initial TCP position (pointing down).
    pub home: [f32; 3],
}

/// Body user-data tags, to find an object from its rigid body.
const TAG_TABLE: u128 = 1 << 20;
const TAG_GRIPPER: u128 = 2 << 20;
const TAG_DROP: u128 = 3 << 20;

/// Why a scene could not be built.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum SceneError {
    #[error("the arm cannot reach its home pose {0:?}")]
    HomeUnreachable([f32; 3]),
    #[error("liquid requested in object {0}, which is not a cup")]
    LiquidNotInCup(usize),
    #[error("too many objects: {0} (at most 16)")]
    TooManyObjects(usize),
    #[error("too many liquid drops: {0} (at most 200)")]
    TooManyDrops(usize),
    #[error("placement of object {0} is not finite")]
    NonFinite(usize),
}

/// The simulated tabletop world.
///
/// Its parts are read through accessors; only the world's own methods (building the scene,
/// the control tick) change them.
pub struct World {
    phys: PhysicsWorld,
    background: Background,
    bodies: Vec<Body>,
    container: Option<ContainerParts>,
    drops: Vec<RigidBodyHandle>,
    arm: Arm,
    gripper: Gripper,
    /// The TCP pose the controller is commanding (actions are deltas from it).
    commanded: EePose,
    /// Control ticks since the start.
    tick: u64,
}

/// Gripper pointing straight down with heading `yaw` about world z.
pub fn down_rotation(yaw: f64) -> na::UnitQuaternion<f64> {
    na::UnitQuaternion::from_axis_angle(&na::Vector3::z_axis(), yaw)
        * na::UnitQuaternion::from_axis_angle(&na::Vector3::x_axis(), core::f64::consts::PI)
}

/// How far a tool rotation leans from pointing straight down (as [`down_rotation`]'s do),
/// radians: 0 for any heading, π/2 for the tool horizontal.
pub fn tilt_from_down(rot: &na::UnitQuaternion<f64>) -> f64 {
    let axis = rot * na::Vector3::z();
    libm::acos((-axis.z).clamp(-1.0, 1.0))
}

/// nalgebra isometry → rapier pose.
pub fn to_pose(iso: &na::Isometry3<f64>) -> Pose {
    let t = iso.translation.vector;
    let q = iso.rotation.quaternion();
    Pose::from_parts(
        Vec3::new(t.x as f32, t.y as f32, t.z as f32),
        Rotation::from_xyzw(q.i as f32, q.j as f32, q.k as f32, q.w as f32).normalize(),
    )
}

/// rapier pose → nalgebra isometry.
pub fn to_iso(p: &Pose) -> na::Isometry3<f64> {
    let t = p.translation;
    let q = p.rotation;
    na::Isometry3::from_parts(
        na::Translation3::new(t.x as f64, t.y as f64, t.z as f64),
        na::UnitQuaternion::from_quaternion(na::Quaternion::new(q.w as f64, q.x as f64, q.y as f64, q.z as f64)),
    )
}

fn yaw_pose(p: &Placement, z: f32) -> Pose {
    Pose::from_parts(Vec3::new(p.x, p.y, z), Rotation::from_rotation_z(p.yaw))
}

impl World {
    /// Builds the scene and places the arm at its home pose.
    pub fn new(spec: &SceneSpec) -> Result<World, SceneError> {
        if spec.objects.len() > 16 {
            return Err(SceneError::TooManyObjects(spec.objects.len()));
        }
        if spec.drops > 200 {
            return Err(SceneError::TooManyDrops(spec.drops));
        }
        for (i, (_, p)) in spec.objects.iter().enumerate() {
            if !(p.x.is_finite() && p.y.is_finite() && p.yaw.is_finite()) {
                return Err(SceneError::NonFinite(i));
            }
        }
        let mut phys = PhysicsWorld::new();
        phys.gravity = Vec3::new(0.0, 0.0, -9.81);
        phys.integration_parameters.dt = 1.0 / (CONTROL_HZ as f32 * PHYSICS_SUBSTEPS as f32);
        // The 4 ms step is short enough that two solver iterations hold stacks and liquid.
        phys.integration_parameters.num_solver_iterations = SOLVER_ITERATIONS;

        // The table: a fixed slab whose top face is z = 0.
        phys.insert(
            RigidBodyBuilder::fixed().translation(Vec3::new(0.25, 0.0, -0.02)).user_data(TAG_TABLE),
            ColliderBuilder::cuboid(0.6, 0.6, 0.02).friction(0.8),
        );

        let mut bodies = Vec::new();
        for (i, (desc, p)) in spec.objects.iter().enumerate() {
            let handle = insert_object(&mut phys, desc, p, i as u128);
            bodies.push(Body { desc: desc.clone(), handle });
        }

        let container = spec.container.map(|(p, open)| insert_container(&mut phys, &mut bodies, &p, open));

        let mut drops = Vec::new();
        if let Some(cup) = spec.liquid_in {
            let (desc, p) = spec.objects.get(cup).ok_or(SceneError::LiquidNotInCup(cup))?;
            if desc.shape != Shape::Cup {
                return Err(SceneError::LiquidNotInCup(cup));
            }
            drops = insert_drops(&mut phys, desc, p, spec.drops);
        }

        // The gripper: one kinematic body, palm and two finger pads as colliders.
        let home = na::Isometry3::from_parts(
            na::Translation3::new(spec.home[0] as f64, spec.home[1] as f64, spec.home[2] as f64),
            down_rotation(0.0),
        );
        let kin = Ur3::new();
        // Elbow up, wrist down, facing +x: the configuration the tabletop work stays in.
        let seed: Joints = [2.6, -2.0, 1.7, -1.3, -core::f64::consts::FRAC_PI_2, -2.1];
        let joints = kin.ik_nearest(&flange_of_tcp(&home), &seed).map_err(|_| SceneError::HomeUnreachable(spec.home))?;
        let arm = Arm { kin, joints, ik_failures: 0 };
        let tcp = arm.tcp();
        let gbody = phys.insert_body(RigidBodyBuilder::kinematic_position_based().pose(to_pose(&tcp.to_isometry())).user_data(TAG_GRIPPER));
        let palm = phys.insert_collider(
            ColliderBuilder::cuboid(PALM_HALF[0], PALM_HALF[1], PALM_HALF[2]).translation(Vec3::new(0.0, 0.0, PALM_Z)),
            Some(gbody),
        );
        let mut fingers = [palm; 2];
        for (k, side) in [-1.0f32, 1.0].iter().enumerate() {
            fingers[k] = phys.insert_collider(
                ColliderBuilder::cuboid(FINGER_HALF[0], FINGER_HALF[1], FINGER_HALF[2])
                    .translation(finger_offset(GRIPPER_MAX_WIDTH, *side))
                    .friction(1.0),
                Some(gbody),
            );
        }
        let gripper = Gripper { body: gbody, palm, fingers, width: GRIPPER_MAX_WIDTH, command: 0.0, grasp: None };
        let mut world = World { phys, background: spec.background, bodies, container, drops, arm, gripper, commanded: tcp, tick: 0 };
        // Let the scene settle (drops fall into their cup) before the episode starts.
        for _ in 0..40 {
            world.phys.step();
        }
        Ok(world)
    }

    /// The object a handle names.
    pub fn body(&self, id: ObjectId) -> Option<&Body> {
        self.bodies.get(id.0 as usize)
    }

    /// The rapier world: bodies, colliders, joints and the queries over them.
    pub fn phys(&self) -> &PhysicsWorld {
        &self.phys
    }

    /// The table's look.
    pub fn background(&self) -> Background {
        self.background
    }

    /// The container, its lid and their hinge, where the scene has one.
    pub fn container(&self) -> Option<ContainerParts> {
        self.container
    }

    /// The liquid's drops.
    pub fn drops(&self) -> &[RigidBodyHandle] {
        &self.drops
    }

    /// The arm: its kinematics, joints and IK record.
    pub fn arm(&self) -> &Arm {
        &self.arm
    }

    /// The parallel gripper: its bodies, opening and command.
    pub fn gripper(&self) -> &Gripper {
        &self.gripper
    }

    /// The TCP pose the controller is commanding (actions are deltas from it).
    pub fn commanded(&self) -> EePose {
        self.commanded
    }

    /// Control ticks since the start.
    pub fn tick(&self) -> u64 {
        self.tick
    }

    /// What an object of this world is (shape, colour, size); `id` from [`World::ids`] or
    /// the world's own fields.
    pub fn desc(&self, id: ObjectId) -> &ObjectDesc {
        &self.bodies[id.0 as usize].desc
    }

    /// How many objects the scene holds (the liquid's drops not counted).
    pub fn object_count(&self) -> usize {
        self.bodies.len()
    }

    /// World pose of an object.
    pub fn pose(&self, id: ObjectId) -> Pose {
        match self.body(id).and_then(|b| self.phys.bodies.get(b.handle)) {
            Some(rb) => *rb.position(),
            None => Pose::IDENTITY,
        }
    }

    /// The object handles, in order.
    pub fn ids(&self) -> impl Iterator<Item = ObjectId> + '_ {
        (0..self.bodies.len()).map(|i| ObjectId(i as u16))
    }

    /// First object with this shape and colour.
    pub fn find(&self, shape: Shape, colour: Option<Colour>) -> Option<ObjectId> {
        self.ids().find(|id| {
            let d = &self.bodies[id.0 as usize].desc;
            d.shape == shape && colour.is_none_or(|c| c == d.colour)
        })
    }

    /// Hinge angle of the lid (0 = closed), read from the lid's pose relative to the
    /// container. `None` without a container.
    pub fn lid_angle(&self) -> Option<f32> {
        let parts = self.container?;
        let c = self.pose(parts.container);
        let l = self.pose(parts.lid);
        let rel = c.rotation.inverse() * l.rotation;
        // Rotation about the container's y axis: angle of the lid's x axis in the xz plane.
        let x = rel * Vec3::X;
        Some(libm::atan2f(-x.z, x.x).clamp(0.0, core::f32::consts::PI))
    }

    /// Tool centre point pose the arm actually has.
    pub fn tcp(&self) -> EePose {
        self.arm.tcp()
    }

    /// Advances one 125 Hz control tick towards a setpoint: IK with continuity and
    /// joint-speed limits, gripper fingers and grasping, then physics.
    pub fn control_tick(&mut self, sp: &Setpoint) {
        self.commanded = sp.pose;
        let target = match self.arm.same_branch_ik(&sp.pose, &self.arm.joints) {
            Some(q) => q,
            None => {
                self.arm.ik_failures += 1;
                self.arm.joints
            }
        };
        self.servo_tick(&target, sp.gripper);
    }

    /// Advances one 125 Hz control tick towards joint targets (what `servoj` does on the
    /// controller, each joint limited to its speed), gripper fingers and grasping, then
    /// physics. The virtual UR3 drives the world through this.
    pub fn servo_tick(&mut self, target: &Joints, gripper: f32) {
        let dt = 1.0 / CONTROL_HZ;
        self.arm.joints = crate::robot::exec::servo_step(&self.arm.joints, target, &self.arm.kin.limits, dt);
        let tcp = to_pose(&self.arm.tcp().to_isometry());
        self.update_gripper(gripper, &tcp);
        if let Some(rb) = self.phys.bodies.get_mut(self.gripper.body) {
            rb.set_next_kinematic_position(tcp);
        }
        self.carry_grasped(&tcp);
        for _ in 0..PHYSICS_SUBSTEPS {
            self.phys.step();
        }
        self.tick += 1;
    }

    /// Moves the fingers towards the commanded width; closes on an object only when
    /// both pads touch it, and releases it when the command opens.
    fn update_gripper(&mut self, command: f32, tcp: &Pose) {
        let command = if command.is_finite() { command.clamp(0.0, 1.0) } else { self.gripper.command };
        self.gripper.command = command;
        let target = GRIPPER_MAX_WIDTH * (1.0 - command);
        let step = GRIPPER_SPEED / CONTROL_HZ as f32;
        let g = &self.gripper;
        if let Some(grasp) = g.grasp {
            if target > g.width + 0.004 {
                self.release(grasp);
            } else {
                return;
            }
        }
        let width = self.gripper.width;
        let next = if target > width { (width + step).min(target) } else { (width - step).max(target) };
        if next < width && self.gripper.grasp.is_none() {
            if let Some(obj) = self.object_between_fingers(tcp, next) {
                self.grasp(obj, tcp);
                return;
            }
        }
        self.set_width(next);
    }

    fn set_width(&mut self, width: f32) {
        self.gripper.width = width;
        for (k, side) in [-1.0f32, 1.0].iter().enumerate() {
            if let Some(c) = self.phys.colliders.get_mut(self.gripper.fingers[k]) {
                c.set_translation_wrt_parent(finger_offset(width, *side));
            }
        }
    }

    /// The graspable object both finger pads would intersect at `width`, if any.
    fn object_between_fingers(&self, tcp: &Pose, width: f32) -> Option<ObjectId> {
        let pad = Cuboid::new(Vec3::from_array(FINGER_HALF));
        let mut touched: [Vec<RigidBodyHandle>; 2] = [Vec::new(), Vec::new()];
        for (k, side) in [-1.0f32, 1.0].iter().enumerate() {
            let pose = *tcp * Pose::from_translation(finger_offset(width, *side));
            let filter = QueryFilter::only_dynamic().exclude_rigid_body(self.gripper.body);
            for (_, c) in self.phys.intersect_shape(pose, &pad, filter) {
                if let Some(p) = c.parent() {
                    touched[k].push(p);
                }
            }
        }
        // Both pads on several objects (a stack): the gripper holds the lowest one.
        let mut best: Option<(f32, ObjectId)> = None;
        for h in touched[0].iter().filter(|h| touched[1].contains(h)) {
            let Some(id) = self.bodies.iter().position(|b| b.handle == *h) else { continue };
            let shape = self.bodies[id].desc.shape;
            if !(shape.graspable() || shape == Shape::Lid) {
                continue;
            }
            let z = self.phys.bodies.get(*h).map(|b| b.translation().z).unwrap_or(f32::INFINITY);
            if best.is_none_or(|(bz, _)| z < bz) {
                best = Some((z, ObjectId(id as u16)));
            }
        }
        best.map(|(_, id)| id)
    }

    fn grasp(&mut self, obj: ObjectId, tcp: &Pose) {
        let handle = self.bodies[obj.0 as usize].handle;
        let is_lid = self.bodies[obj.0 as usize].desc.shape == Shape::Lid;
        let Some(rb) = self.phys.bodies.get_mut(handle) else { return };
        let pose = *rb.position();
        rb.set_body_type(RigidBodyType::KinematicPositionBased, true);
        let grasp = if is_lid {
            Grasp::Lid { object: obj, handle_local: pose.inverse_transform_point(tcp.translation) }
        } else {
            Grasp::Rigid { object: obj, rel: tcp.inv_mul(&pose) }
        };
        self.gripper.grasp = Some(grasp);
    }

    fn release(&mut self, grasp: Grasp) {
        let handle = self.bodies[grasp.object().0 as usize].handle;
        if let Some(rb) = self.phys.bodies.get_mut(handle) {
            rb.set_body_type(RigidBodyType::Dynamic, true);
            rb.set_linvel(Vec3::ZERO, true);
            rb.set_angvel(Vec3::ZERO, true);
        }
        self.gripper.grasp = None;
        // Wake everything so stacks resting on the released object settle.
        self.phys.wake_up_all(true);
    }

    /// Moves the held object with the gripper. The lid turns about its hinge to the
    /// angle that brings its handle nearest the tool centre point.
    fn carry_grasped(&mut self, tcp: &Pose) {
        let Some(grasp) = self.gripper.grasp else { return };
        let next = match grasp {
            Grasp::Rigid { rel, .. } => *tcp * rel,
            Grasp::Lid { handle_local, .. } => {
                let Some(parts) = self.container else { return };
                let c = self.pose(parts.container);
                let hinge = Vec3::from_array(parts.hinge_local);
                let lid_dims = self.bodies[parts.lid.0 as usize].desc.dims;
                // Handle relative to the hinge, in the lid's own frame.
                let h_lid = handle_local - Vec3::new(lid_dims.half[0], 0.0, -lid_dims.half[2]);
                let target = c.inverse_transform_point(tcp.translation) - hinge;
                let ang_target = libm::atan2f(target.z, -target.x);
                let ang_handle = libm::atan2f(h_lid.z, -h_lid.x);
                let angle = (ang_target - ang_handle).clamp(0.0, LID_MAX_ANGLE);
                lid_pose(&c, hinge, &lid_dims, angle)
            }
        };
        if let Some(rb) = self.phys.bodies.get_mut(self.bodies[grasp.object().0 as usize].handle) {
            rb.set_next_kinematic_position(next);
        }
    }

    /// Object the gripper holds.
    pub fn grasped(&self) -> Option<ObjectId> {
        self.gripper.grasp.map(|g| g.object())
    }

    /// World positions of the liquid drops.
    pub fn drop_positions(&self) -> Vec<Vec3> {
        self.drops.iter().filter_map(|h| self.phys.bodies.get(*h).map(|b| b.translation())).collect()
    }

    /// The tag a body carries, to tell objects, drops and the gripper apart.
    pub fn body_kind(&self, handle: RigidBodyHandle) -> BodyKind {
        match self.phys.bodies.get(handle).map(|b| b.user_data) {
            Some(TAG_TABLE) => BodyKind::Table,
            Some(TAG_GRIPPER) => BodyKind::Gripper,
            Some(TAG_DROP) => BodyKind::Drop,
            _ => match self.bodies.iter().position(|b| b.handle == handle) {
                Some(i) => BodyKind::Object(ObjectId(i as u16)),
                None => BodyKind::Table,
            },
        }
    }
}

/// What a rigid body of the world is.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum BodyKind {
    Table,
    Gripper,
    Drop,
    Object(ObjectId),
}

/// Position of a finger pad's centre in the gripper frame.
pub(crate) fn finger_offset(width: f32, side: f32) -> Vec3 {
    Vec3::new(0.0, side * (width / 2.0 + FINGER_HALF[1]), FINGER_Z)
}

/// Lid pose for a hinge angle (0 = closed).
fn lid_pose(container: &Pose, hinge: Vec3, lid: &Dimensions, angle: f32) -> Pose {
    // In the lid frame the hinge line passes through (+hx, 0, -hz).
    let hinge_in_lid = Vec3::new(lid.half[0], 0.0, -lid.half[2]);
    let rot = Rotation::from_rotation_y(angle);
    let centre = hinge + rot * (-hinge_in_lid);
    *container * Pose::from_parts(centre, rot)
}

fn insert_object(phys: &mut PhysicsWorld, desc: &ObjectDesc, p: &Placement, tag: u128) -> RigidBodyHandle {
    let h = desc.dims.half;
    let base = yaw_pose(p, 0.0);
    let (body, colliders): (RigidBodyBuilder, Vec<ColliderBuilder>) = match desc.shape {
        Shape::Cup => {
            // A cup: a floor disc and 12 wall staves.
            let r = h[0];
            let height = 2.0 * h[2];
            let wall = CUP_WALL;
            let mut parts = vec![ColliderBuilder::cylinder(0.004, r)
                .rotation(Vec3::new(core::f32::consts::FRAC_PI_2, 0.0, 0.0))
                .translation(Vec3::new(0.0, 0.0, 0.004))];
            let n = 12;
            for i in 0..n {
                let a = i as f32 * core::f32::consts::TAU / n as f32;
                let stave = r * core::f32::consts::PI / n as f32 + 0.001;
                parts.push(
                    ColliderBuilder::cuboid(wall, stave, height / 2.0)
                        .translation(Vec3::new((r - wall) * libm::cosf(a), (r - wall) * libm::sinf(a), height / 2.0))
                        .rotation(Vec3::new(0.0, 0.0, a)),
                );
            }
            (RigidBodyBuilder::dynamic(), parts)
        }
        Shape::Cylinder => (
            RigidBodyBuilder::dynamic(),
            vec![ColliderBuilder::cylinder(h[2], h[0])
                .rotation(Vec3::new(core::f32::consts::FRAC_PI_2, 0.0, 0.0))
                .translation(Vec3::new(0.0, 0.0, h[2]))],
        ),
        // The VIMA-style suite's shapes (`crate::vima`): blocks made of cuboid parts, a cone,
        // and base objects fixed to the table.
        Shape::Cone => (
            RigidBodyBuilder::dynamic(),
            vec![ColliderBuilder::cone(h[2], h[0])
                .rotation(Vec3::new(core::f32::consts::FRAC_PI_2, 0.0, 0.0))
                .translation(Vec3::new(0.0, 0.0, h[2]))],
        ),
        Shape::Cross | Shape::Bracket | Shape::Tee => {
            let s = desc.size.scale();
            let bar = 0.009 * s;
            let parts: [([f32; 3], [f32; 2]); 2] = match desc.shape {
                Shape::Cross => [([h[0], bar, h[2]], [0.0, 0.0]), ([bar, h[1], h[2]], [0.0, 0.0])],
                // A long bar along x and a short leg along +y at its +x end.
                Shape::Bracket => [([h[0], bar, h[2]], [0.0, 0.0]), ([bar, 0.014 * s, h[2]], [h[0] - bar, bar + 0.014 * s])],
                // The stem along y (grasped across it), the bar across its +y end.
                _ => [([bar, 0.02 * s, h[2]], [0.0, 0.0]), ([h[0], bar, h[2]], [0.0, 0.02 * s + bar])],
            };
            let colliders = parts
                .iter()
                .map(|(half, at)| ColliderBuilder::cuboid(half[0], half[1], half[2]).translation(Vec3::new(at[0], at[1], h[2])))
                .collect();
            (RigidBodyBuilder::dynamic(), colliders)
        }
        Shape::Tile => (RigidBodyBuilder::fixed(), vec![ColliderBuilder::cuboid(h[0], h[1], h[2]).translation(Vec3::new(0.0, 0.0, h[2]))]),
        Shape::Plate => (
            RigidBodyBuilder::fixed(),
            vec![ColliderBuilder::cylinder(h[2], h[0])
                .rotation(Vec3::new(core::f32::consts::FRAC_PI_2, 0.0, 0.0))
                .translation(Vec3::new(0.0, 0.0, h[2]))],
        ),
        Shape::Frame => {
            let wall = FRAME_WALL / 2.0;
            let walls = [
                ([h[0], wall, h[2]], [0.0, h[1] - wall]),
                ([h[0], wall, h[2]], [0.0, -h[1] + wall]),
                ([wall, h[1], h[2]], [h[0] - wall, 0.0]),
                ([wall, h[1], h[2]], [-h[0] + wall, 0.0]),
            ];
            let colliders = walls
                .iter()
                .map(|(half, at)| ColliderBuilder::cuboid(half[0], half[1], half[2]).translation(Vec3::new(at[0], at[1], h[2])))
                .collect();
            (RigidBodyBuilder::fixed(), colliders)
        }
        _ => (RigidBodyBuilder::dynamic(), vec![ColliderBuilder::cuboid(h[0], h[1], h[2]).translation(Vec3::new(0.0, 0.0, h[2]))]),
    };
    let handle = phys.insert_body(body.pose(base).user_data(tag).angular_damping(0.5).linear_damping(0.1));
    for c in colliders {
        phys.insert_collider(c.density(400.0).friction(0.9), Some(handle));
    }
    handle
}

fn insert_container(phys: &mut PhysicsWorld, bodies: &mut Vec<Body>, p: &Placement, open: bool) -> ContainerParts {
    let cdesc = ObjectDesc::new(Shape::Container, Colour::Grey, Size::Medium);
    let ldesc = ObjectDesc::new(Shape::Lid, Colour::Grey, Size::Medium);
    let h = cdesc.dims.half;
    let wall = 0.005;
    let cid = ObjectId(bodies.len() as u16);
    let lid_id = ObjectId(cid.0 + 1);
    let pose = yaw_pose(p, 0.0);
    let cbody = phys.insert_body(RigidBodyBuilder::fixed().pose(pose).user_data(cid.0 as u128));
    let height = 2.0 * h[2];
    let parts = [
        ([h[0], h[1], wall / 2.0], [0.0, 0.0, wall / 2.0]),
        ([wall / 2.0, h[1], h[2]], [h[0] - wall / 2.0, 0.0, h[2]]),
        ([wall / 2.0, h[1], h[2]], [-h[0] + wall / 2.0, 0.0, h[2]]),
        ([h[0], wall / 2.0, h[2]], [0.0, h[1] - wall / 2.0, h[2]]),
        ([h[0], wall / 2.0, h[2]], [0.0, -h[1] + wall / 2.0, h[2]]),
    ];
    for (half, at) in parts {
        phys.insert_collider(
            ColliderBuilder::cuboid(half[0], half[1], half[2]).translation(Vec3::from_array(at)).friction(0.7),
            Some(cbody),
        );
    }
    bodies.push(Body { desc: cdesc, handle: cbody });

    // The lid, hinged along the container's back (+x) top edge.
    let lh = ldesc.dims.half;
    let hinge = Vec3::new(h[0], 0.0, height);
    let angle = if open { LID_MAX_ANGLE } else { 0.0 };
    let lpose = lid_pose(&pose, hinge, &ldesc.dims, angle);
    let lbody = phys.insert_body(RigidBodyBuilder::dynamic().pose(lpose).user_data(lid_id.0 as u128).angular_damping(2.0));
    phys.insert_collider(ColliderBuilder::cuboid(lh[0], lh[1], lh[2]).density(300.0).friction(0.7), Some(lbody));
    // Handle: a bar along y on two posts, near the front (−x) edge.
    let hx = -lh[0] + HANDLE_INSET;
    phys.insert_collider(
        ColliderBuilder::cuboid(0.007, 0.03, 0.006).translation(Vec3::new(hx, 0.0, lh[2] + HANDLE_RISE)).density(300.0),
        Some(lbody),
    );
    for y in [-0.026f32, 0.026] {
        phys.insert_collider(
            ColliderBuilder::cuboid(0.004, 0.004, HANDLE_RISE / 2.0)
                .translation(Vec3::new(hx, y, lh[2] + HANDLE_RISE / 2.0))
                .density(300.0),
            Some(lbody),
        );
    }
    let joint = RevoluteJointBuilder::new(Vec3::Y)
        .local_anchor1(hinge)
        .local_anchor2(Vec3::new(lh[0], 0.0, -lh[2]))
        .limits([0.0, LID_MAX_ANGLE])
        .motor_velocity(0.0, 0.02);
    let hinge_handle = phys.insert_impulse_joint(cbody, lbody, joint);
    bodies.push(Body { desc: ldesc, handle: lbody });
    ContainerParts { container: cid, lid: lid_id, hinge: hinge_handle, hinge_local: hinge.to_array() }
}

fn insert_drops(phys: &mut PhysicsWorld, cup: &ObjectDesc, p: &Placement, n: usize) -> Vec<RigidBodyHandle> {
    let inner = cup.dims.half[0] - 2.0 * CUP_WALL - DROP_RADIUS - 0.001;
    let per_layer = 7;
    let mut out = Vec::with_capacity(n);
    for i in 0..n {
        let layer = i / per_layer;
        let k = i % per_layer;
        let (dx, dy) = if k == 0 {
            (0.0, 0.0)
        } else {
            let a = (k as f32 + 0.5 * layer as f32) * core::f32::consts::TAU / (per_layer - 1) as f32;
            (inner * libm::cosf(a), inner * libm::sinf(a))
        };
        let z = 0.009 + DROP_RADIUS + layer as f32 * (2.0 * DROP_RADIUS + 0.0015);
        let (h, _) = phys.insert(
            RigidBodyBuilder::dynamic().translation(Vec3::new(p.x + dx, p.y + dy, z)).user_data(TAG_DROP).linear_damping(0.05),
            ColliderBuilder::ball(DROP_RADIUS).density(1000.0).friction(0.05).restitution(0.0),
        );
        out.push(h);
    }
    out
}
