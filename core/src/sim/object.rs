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
}

impl Shape {
    /// All shapes, in token order.
    pub const ALL: [Shape; 7] = [
        Shape::Cube,
        Shape::Brick,
        Shape::Cylinder,
        Shape::Cup,
        Shape::Container,
        Shape::Lid,
        Shape::Liquid,
    ];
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
        }
    }
    /// Index used in observation tokens.
    pub fn index(self) -> usize {
        Shape::ALL.iter().position(|s| *s == self).unwrap_or(0)
    }
    /// Parses a noun; `None` if it names no shape.
    pub fn from_noun(s: &str) -> Option<Shape> {
        Shape::ALL.iter().copied().find(|x| x.noun() == s)
    }
    /// Whether the gripper may pick this shape up and carry it.
    pub fn graspable(self) -> bool {
        matches!(self, Shape::Cube | Shape::Brick | Shape::Cylinder | Shape::Cup)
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
}

impl Colour {
    /// Colours an object to be manipulated may have.
    pub const OBJECT: [Colour; 8] = [
        Colour::Red,
        Colour::Green,
        Colour::Blue,
        Colour::Yellow,
        Colour::Purple,
        Colour::Orange,
        Colour::Cyan,
        Colour::White,
    ];
    /// All colours, in token order.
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
        }
    }
    /// Index used in observation tokens.
    pub fn index(self) -> usize {
        Colour::ALL.iter().position(|c| *c == self).unwrap_or(0)
    }
    /// Parses an adjective; `None` if it names no colour.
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
        match self.shape {
            Shape::Container | Shape::Lid | Shape::Liquid => format!("the {}", self.shape.noun()),
            _ => format!("the {} {}", self.colour.adjective(), self.shape.noun()),
        }
    }
}
