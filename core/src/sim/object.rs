//! The things on the table: their shapes, colours and sizes, and the names a prompt
//! uses for them.
use crate::prelude::*;
use core::fmt;
use serde::{Deserialize, Serialize};

/// What an object is, as a person would name it.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Shape {
    /// A cube, graspable from any side.
    Cube,
    /// A rectangular block, longer than it is wide.
    Brick,
    /// A solid upright cylinder.
    Cylinder,
    /// An open-topped cup; it can hold liquid.
    Cup,
    /// The open box that objects are put into; fixed to the table.
    Container,
    /// The container's hinged lid, with a handle near its front edge.
    Lid,
    /// The liquid in the pour tasks, seen as one blob (the centroid of its drops).
    Liquid,
    // The VIMA-style suite's shapes (`crate::vima`), after the real-world ones so that
    // those keep their token indices.
    /// A solid upright cone (VIMA-Bench's round objects); graspable near its base.
    Cone,
    /// A plus-shaped block: two crossing bars.
    Cross,
    /// An L-shaped block: a long bar with a short leg at one end.
    Bracket,
    /// A T-shaped block: a stem with a bar across its end; grasped by the stem.
    Tee,
    /// A flat square plate that objects are put on; fixed to the table.
    Tile,
    /// A flat round plate that objects are put on; fixed to the table.
    Plate,
    /// A square outline (four low walls) that objects are put into; fixed to the table.
    Frame,
}

impl Shape {
    /// The real-world suite's shapes, in token order (the model's object features one-hot
    /// over these; the VIMA-style shapes are in [`Shape::EVERY`] only).
    pub const ALL: [Shape; 7] = [Shape::Cube, Shape::Brick, Shape::Cylinder, Shape::Cup, Shape::Container, Shape::Lid, Shape::Liquid];
    /// The VIMA-style suite's shapes (`crate::vima`).
    pub const VIMA: [Shape; 7] = [Shape::Cone, Shape::Cross, Shape::Bracket, Shape::Tee, Shape::Tile, Shape::Plate, Shape::Frame];
    /// Every shape: [`Shape::ALL`] then [`Shape::VIMA`].
    pub const EVERY: [Shape; 14] = concat(Shape::ALL, Shape::VIMA);
    /// The word a prompt uses.
    pub fn noun(self) -> &'static str {
        match self {
            Shape::Cube => "cube",
            Shape::Brick => "brick",
            Shape::Cylinder => "cylinder",
            Shape::Cup => "cup",
            Shape::Container => "container",
            Shape::Lid => "lid",
            Shape::Liquid => "liquid",
            Shape::Cone => "cone",
            Shape::Cross => "cross",
            Shape::Bracket => "bracket",
            Shape::Tee => "tee",
            Shape::Tile => "tile",
            Shape::Plate => "plate",
            Shape::Frame => "frame",
        }
    }
    /// Index used in observation tokens (the real-world shapes first, as in [`Shape::ALL`]).
    pub fn index(self) -> usize {
        Shape::EVERY.iter().position(|s| *s == self).unwrap_or(0)
    }
    /// Parses a noun of the real-world suite ([`Shape::ALL`]); `None` if it names none.
    pub fn from_noun(s: &str) -> Option<Shape> {
        Shape::ALL.iter().copied().find(|x| x.noun() == s)
    }
    /// Whether the gripper may pick this shape up and carry it.
    pub fn graspable(self) -> bool {
        matches!(self, Shape::Cube | Shape::Brick | Shape::Cylinder | Shape::Cup | Shape::Cone | Shape::Cross | Shape::Bracket | Shape::Tee)
    }
    /// Whether the shape is a fixed base that objects are put on or into (VIMA's "base objects").
    pub fn is_base(self) -> bool {
        matches!(self, Shape::Tile | Shape::Plate | Shape::Frame)
    }
}

impl fmt::Display for Shape {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.noun())
    }
}

/// Surface colour of an object.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Colour {
    Red,
    Green,
    Blue,
    Yellow,
    Purple,
    Orange,
    Cyan,
    White,
    /// The container and its lid.
    Grey,
    /// The liquid.
    Water,
    // Colours of the VIMA-style suite only (after the real-world ones, keeping their indices).
    Pink,
    Brown,
    Olive,
}

impl Colour {
    /// Colours an object to be manipulated may have.
    pub const OBJECT: [Colour; 8] =
        [Colour::Red, Colour::Green, Colour::Blue, Colour::Yellow, Colour::Purple, Colour::Orange, Colour::Cyan, Colour::White];
    /// The real-world suite's colours, in token order (the model's object features one-hot
    /// over these; the VIMA-style suite's extra colours are in [`Colour::EVERY`] only).
    pub const ALL: [Colour; 10] = [
        Colour::Red,
        Colour::Green,
        Colour::Blue,
        Colour::Yellow,
        Colour::Purple,
        Colour::Orange,
        Colour::Cyan,
        Colour::White,
        Colour::Grey,
        Colour::Water,
    ];
    /// The VIMA-style suite's extra colours (`crate::vima`).
    pub const VIMA: [Colour; 3] = [Colour::Pink, Colour::Brown, Colour::Olive];
    /// Every colour: [`Colour::ALL`] then [`Colour::VIMA`].
    pub const EVERY: [Colour; 13] = concat(Colour::ALL, Colour::VIMA);
    /// The word a prompt uses.
    pub fn adjective(self) -> &'static str {
        match self {
            Colour::Red => "red",
            Colour::Green => "green",
            Colour::Blue => "blue",
            Colour::Yellow => "yellow",
            Colour::Purple => "purple",
            Colour::Orange => "orange",
            Colour::Cyan => "cyan",
            Colour::White => "white",
            Colour::Grey => "grey",
            Colour::Water => "water",
            Colour::Pink => "pink",
            Colour::Brown => "brown",
            Colour::Olive => "olive",
        }
    }
    /// Index used in observation tokens (the real-world colours first, as in [`Colour::ALL`]).
    pub fn index(self) -> usize {
        Colour::EVERY.iter().position(|c| *c == self).unwrap_or(0)
    }
    /// Parses an adjective of the real-world suite ([`Colour::ALL`]); `None` if it names none.
    pub fn from_adjective(s: &str) -> Option<Colour> {
        Colour::ALL.iter().copied().find(|x| x.adjective() == s)
    }
    /// sRGB for pictures.
    pub fn rgb(self) -> [u8; 3] {
        match self {
            Colour::Red => [214, 48, 49],
            Colour::Green => [46, 160, 67],
            Colour::Blue => [45, 98, 214],
            Colour::Yellow => [240, 200, 40],
            Colour::Purple => [136, 72, 190],
            Colour::Orange => [240, 130, 30],
            Colour::Cyan => [40, 190, 200],
            Colour::White => [235, 235, 230],
            Colour::Grey => [120, 124, 130],
            Colour::Water => [90, 170, 255],
            Colour::Pink => [240, 140, 190],
            Colour::Brown => [130, 82, 45],
            Colour::Olive => [128, 128, 30],
        }
    }
}

impl fmt::Display for Colour {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.adjective())
    }
}

/// Size class of a graspable object.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Size {
    Small,
    Medium,
    Large,
}

impl Size {
    pub const ALL: [Size; 3] = [Size::Small, Size::Medium, Size::Large];
    /// Scale factor on the shape's nominal dimensions.
    pub fn scale(self) -> f32 {
        match self {
            Size::Small => 0.75,
            Size::Medium => 1.0,
            Size::Large => 1.2,
        }
    }
    pub fn adjective(self) -> &'static str {
        match self {
            Size::Small => "small",
            Size::Medium => "medium",
            Size::Large => "large",
        }
    }
}

/// A handle to one object of a scene (its index in the scene's object list).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
pub struct ObjectId(pub u16);

/// The dimensions of an object, in metres.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Dimensions {
    /// Half extents of the object's bounding box in its own frame (x, y, z).
    pub half: [f32; 3],
}

impl Dimensions {
    /// Nominal dimensions of a graspable shape at a size.
    pub fn of(shape: Shape, size: Size) -> Dimensions {
        let s = size.scale();
        let half = match shape {
            Shape::Cube => [0.02 * s, 0.02 * s, 0.02 * s],
            Shape::Brick => [0.032 * s, 0.018 * s, 0.018 * s],
            Shape::Cylinder => [0.019 * s, 0.019 * s, 0.024 * s],
            Shape::Cup => [0.03 * s, 0.03 * s, 0.045],
            Shape::Container => [0.075, 0.07, 0.032],
            Shape::Lid => [0.075, 0.07, 0.004],
            Shape::Liquid => [0.0, 0.0, 0.0],
            // The VIMA-style shapes (see `sim::world::insert_object` for their parts).
            Shape::Cone => [0.022 * s, 0.022 * s, 0.024 * s],
            Shape::Cross => [0.032 * s, 0.032 * s, 0.014 * s],
            // Bounding half extents about the grasped bar's centre (the body origin).
            Shape::Bracket => [0.036 * s, 0.037 * s, 0.014 * s],
            Shape::Tee => [0.032 * s, 0.038 * s, 0.014 * s],
            Shape::Tile => [0.06 * s, 0.06 * s, 0.004],
            Shape::Plate => [0.06 * s, 0.06 * s, 0.004],
            Shape::Frame => [0.065 * s, 0.065 * s, 0.006],
        };
        Dimensions { half }
    }
    /// Height of the object.
    pub fn height(&self) -> f32 {
        2.0 * self.half[2]
    }
}

/// What an object is: the fixed description a prompt refers to.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ObjectDesc {
    pub shape: Shape,
    pub colour: Colour,
    pub size: Size,
    pub dims: Dimensions,
}

impl ObjectDesc {
    pub fn new(shape: Shape, colour: Colour, size: Size) -> ObjectDesc {
        ObjectDesc { shape, colour, size, dims: Dimensions::of(shape, size) }
    }
    /// "the red cube", "the container".
    pub fn name(&self) -> String {
        object_name(self.shape, self.colour)
    }
}

/// How prompts name an object: "the red cube"; the container, the lid and the liquid are one
/// of a kind and have no colour ("the container").
pub fn object_name(shape: Shape, colour: Colour) -> String {
    match shape {
        Shape::Container | Shape::Lid | Shape::Liquid => format!("the {}", shape.noun()),
        _ => format!("the {} {}", colour.adjective(), shape.noun()),
    }
}
