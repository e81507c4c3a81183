//! Pictures of the world: the scene as drawable primitives, for the renderer.
use crate::prelude::*;
use crate::render::{Drawable, Primitive};
use crate::sim::object::Colour;
use crate::sim::world::{to_iso, BodyKind, World, PALM_HALF};
use nalgebra as na;

const ARM_RGB: [u8; 3] = [170, 180, 195];
const GRIPPER_RGB: [u8; 3] = [60, 64, 72];

fn iso32(i: &na::Isometry3<f64>) -> na::Isometry3<f32> {
    i.cast::<f32>()
}

impl World {
    /// Everything visible, as posed primitives: objects, drops, gripper and arm links.
    pub fn drawables(&self) -> Vec<Drawable> {
        let mut out = Vec::new();
        for (_, c) in self.phys().colliders.iter() {
            let Some(parent) = c.parent() else { continue };
            let rgb = match self.body_kind(parent) {
                BodyKind::Table => continue,
                BodyKind::Gripper => GRIPPER_RGB,
                BodyKind::Drop => Colour::Water.rgb(),
                BodyKind::Object(id) => self.desc(id).colour.rgb(),
            };
            let pose = iso32(&to_iso(c.position()));
            let shape = c.shape();
            let prim = if let Some(b) = shape.as_cuboid() {
                Primitive::Cuboid { half: b.half_extents.to_array() }
            } else if let Some(b) = shape.as_ball() {
                Primitive::Ball { radius: b.radius }
            } else if let Some(cy) = shape.as_shape::<rapier3d::parry::shape::Cylinder>() {
                // parry's cylinders stand along their local y axis; the renderer's along z.
                let turn = na::UnitQuaternion::from_axis_angle(&na::Vector3::x_axis(), -core::f32::consts::FRAC_PI_2);
                out.push(Drawable {
                    shape: Primitive::Cylinder { radius: cy.radius, half_height: cy.half_height },
                    pose: pose * turn,
                    rgb,
                });
                continue;
            } else {
                continue;
            };
            out.push(Drawable { shape: prim, pose, rgb });
        }
        // Arm links as capsules between successive joint frames, up to the gripper palm.
        let frames = self.arm().kin.link_frames(&self.arm().joints);
        let mut points: Vec<na::Point3<f32>> = frames.iter().map(|f| iso32(f) * na::Point3::origin()).collect();
        let tcp = iso32(&self.tcp().to_isometry());
        let palm_top = tcp * na::Point3::new(0.0, 0.0, crate::sim::world::PALM_Z - PALM_HALF[2]);
        points.push(palm_top);
        for pair in points.windows(2) {
            let (a, b) = (pair[0], pair[1]);
            if (b - a).norm() < 1e-4 {
                continue;
            }
            out.push(Drawable {
                shape: Primitive::Capsule { a: a.coords.into(), b: b.coords.into(), radius: 0.022 },
                pose: na::Isometry3::identity(),
                rgb: ARM_RGB,
            });
        }
        out
    }
}
