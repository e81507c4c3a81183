//! Episode monitoring: the paper's staged score for Place and Stack & Place
//! (reach/nest 20, grasp/transport 20, reasoning branch 30, placement 30) and the
//! redundant actions it penalises (opening a lid that is already open).
use crate::sim::object::ObjectId;
use crate::sim::predicates as pred;
use crate::sim::tasks::{Task, Variant};
use crate::sim::world::World;
use serde::{Deserialize, Serialize};

/// Points of each stage.
pub const STAGE_POINTS: [u32; 4] = [20, 20, 30, 30];
/// Tool distance to the object that counts as reaching it, metres.
pub const REACH_DIST: f32 = 0.03;
/// Height an object must be lifted to count as grasped and carried, metres.
pub const LIFT_HEIGHT: f32 = 0.03;

/// What happened during an episode, accumulated tick by tick.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Monitor {
    pub lid_initially_open: bool,
    pub min_reach: f32,
    pub max_lift: f32,
    pub nested: bool,
    pub stack_lifted: bool,
    pub lid_opened: bool,
    pub lid_grasped: bool,
    /// Attempts to open a lid that was already open (grasps of the open lid before placing).
    pub redundant_opens: u32,
    pub placed: bool,
    last_grasp: Option<u16>,
}

/// The staged score of an episode (zero stages for variants without one).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct StagedScore {
    pub stages: [u32; 4],
}

impl StagedScore {
    pub fn total(&self) -> u32 {
        self.stages.iter().sum()
    }
}

impl Monitor {
    pub fn new(w: &World) -> Monitor {
        Monitor { lid_initially_open: pred::lid_open(w), min_reach: f32::INFINITY, ..Default::default() }
    }

    /// Records one control tick.
    pub fn observe(&mut self, task: &Task, w: &World) {
        let x = task.object.unwrap_or(ObjectId(0));
        let bottom = task.target.unwrap_or(ObjectId(0));
        let stacked = matches!(task.spec.variant, Variant::StackPlaceLidClosed | Variant::StackPlaceLidOpen);
        let tcp = w.tcp().pos;
        let p = w.pose(x).translation;
        let (dx, dy) = (tcp.x as f32 - p.x, tcp.y as f32 - p.y);
        let d = libm::sqrtf(dx * dx + dy * dy);
        self.min_reach = self.min_reach.min(d);
        if w.grasped() == Some(x) {
            self.max_lift = self.max_lift.max(pred::lift(w, x));
        }
        if stacked && pred::on_top(w, x, bottom) {
            self.nested = true;
        }
        if stacked && w.grasped() == Some(bottom) && pred::lift(w, bottom) > LIFT_HEIGHT {
            let xp = w.pose(x).translation;
            let bp = w.pose(bottom).translation;
            if xp.z > bp.z + 0.01 && (xp.x - bp.x).abs() < 0.04 && (xp.y - bp.y).abs() < 0.04 {
                self.stack_lifted = true;
            }
        }
        if let Some(lid) = task.lid {
            let g = w.grasped().map(|o| o.0);
            if g == Some(lid.0) && self.last_grasp != Some(lid.0) {
                self.lid_grasped = true;
                if self.lid_initially_open && !self.placed && !pred::in_container(w, x) {
                    self.redundant_opens += 1;
                }
            }
            self.last_grasp = g;
        }
        if !self.lid_initially_open && pred::lid_open(w) {
            self.lid_opened = true;
        }
        if pred::in_container(w, x) {
            self.placed = true;
        }
    }

    /// A horizon task's progress at the end of the episode (its staged score, as subtasks):
    /// how many of the `T` subtasks it needs are done, and `T`. The "open" counts once the lid
    /// was opened, each "put" when its object ends in the container, and the "close" when the
    /// lid ends closed with every object in. `None` for the suite's variants.
    pub fn horizon_progress(&self, task: &Task, w: &World) -> Option<(u32, u32)> {
        let shape = task.horizon?;
        let inside = task.placed.iter().filter(|o| pred::in_container(w, **o)).count();
        let opened = shape.lid_closed && self.lid_opened;
        let closed = shape.close && inside == task.placed.len() && pred::lid_closed(w);
        Some(((opened as usize + inside + closed as usize) as u32, shape.subtasks() as u32))
    }

    /// The staged score at the end of the episode.
    pub fn score(&self, task: &Task, w: &World) -> StagedScore {
        if !task.spec.variant.staged() {
            return StagedScore::default();
        }
        let x = task.object.unwrap_or(ObjectId(0));
        let y = task.target.unwrap_or(ObjectId(0));
        let stacked = matches!(task.spec.variant, Variant::StackPlaceLidClosed | Variant::StackPlaceLidOpen);
        let s1 = if stacked { self.nested } else { self.min_reach < REACH_DIST };
        let s2 = if stacked { self.stack_lifted } else { self.max_lift > LIFT_HEIGHT };
        let s3 = if self.lid_initially_open { self.redundant_opens == 0 && self.placed } else { self.lid_opened };
        let s4 = if stacked { pred::in_container(w, x) && pred::in_container(w, y) } else { pred::in_container(w, x) };
        let mut stages = [0; 4];
        for (i, ok) in [s1, s2, s3, s4].iter().enumerate() {
            if *ok {
                stages[i] = STAGE_POINTS[i];
            }
        }
        StagedScore { stages }
    }
}
