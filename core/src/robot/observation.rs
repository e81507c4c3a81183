//! What a policy sees, whoever builds it: the simulator's cameras
//! (`crate::sim::observation`), or the UR3 client from RTDE's joint angles and a detector's
//! object tokens.
use crate::prelude::*;
use crate::sim::object::{Colour, Shape};
use serde::{Deserialize, Serialize};

/// One object as a camera-based detector would report it.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ObjectToken {
    /// The object's slot (stable over the episode); the liquid takes the slot after the objects.
    pub slot: u16,
    pub shape: Shape,
    pub colour: Colour,
    /// Full extents of the bounding box, metres.
    pub size: [f32; 3],
    /// Position of the object's base centre (overhead: world frame; wrist: gripper frame).
    pub position: [f32; 3],
    /// Orientation quaternion `[x, y, z, w]` in the same frame.
    pub orientation: [f32; 4],
}

/// One observation.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Observation {
    /// Control tick (125 Hz) at which it was taken.
    pub tick: u64,
    pub overhead: Vec<ObjectToken>,
    pub wrist: Vec<ObjectToken>,
    /// Joint angles, radians.
    pub joints: [f32; 6],
    /// Distance between the finger pads, metres.
    pub gripper_width: f32,
}

impl Observation {
    /// Proprioception: the six joint angles and the gripper width.
    pub fn proprio(&self) -> [f32; 7] {
        let j = self.joints;
        [j[0], j[1], j[2], j[3], j[4], j[5], self.gripper_width]
    }
}
