//! The RTDE wire format (protocol version 2), both directions, without `std`.
//!
//! Every packet is `uint16 size` (the whole packet, header included) · `uint8 type` ·
//! payload, big-endian. The same type byte carries a different payload from client to
//! controller than back, so there are two message enums: [`ClientMessage`] (what a client
//! sends) and [`ServerMessage`] (what the controller sends). Data packages carry their
//! fields packed in the order and types of a recipe; [`Recipe`] packs and unpacks them.
//!
//! Decoding never panics and never allocates more than the packet it reads (at most
//! 65,535 bytes): every length comes from the packet itself.
//!
//! One type per file: `field.rs` ([`FieldType`], [`Value`]), `recipe.rs` ([`RecipeEntry`],
//! [`Recipe`], [`DataPackage`]), `message.rs` ([`ClientMessage`], [`ServerMessage`],
//! [`TextMessage`] and its [`Level`]), `error.rs` ([`DecodeError`]), `framer.rs`
//! ([`split_packet`], [`Framer`]) and `reader.rs` (the bounds-checked reader they share).
use crate::prelude::*;
use core::fmt;

/// The controller's RTDE TCP port.
pub const RTDE_PORT: u16 = 30004;
/// The protocol version this codec speaks.
pub const PROTOCOL_VERSION: u16 = 2;
/// Bytes of the packet header (size and type).
pub const HEADER_LEN: usize = 3;
/// Largest packet the 16-bit size field allows.
pub const MAX_PACKET_LEN: usize = u16::MAX as usize;

/// Packet type bytes.
pub mod kind {
    /// `V`: request protocol version.
    pub const REQUEST_PROTOCOL_VERSION: u8 = b'V';
    /// `v`: get controller version.
    pub const GET_URCONTROL_VERSION: u8 = b'v';
    /// `M`: text message.
    pub const TEXT_MESSAGE: u8 = b'M';
    /// `U`: data package.
    pub const DATA_PACKAGE: u8 = b'U';
    /// `O`: control package setup outputs.
    pub const SETUP_OUTPUTS: u8 = b'O';
    /// `I`: control package setup inputs.
    pub const SETUP_INPUTS: u8 = b'I';
    /// `S`: control package start.
    pub const START: u8 = b'S';
    /// `P`: control package pause.
    pub const PAUSE: u8 = b'P';
}

mod error;
mod field;
mod framer;
mod message;
mod reader;
mod recipe;
#[cfg(test)]
mod tests;

pub use error::DecodeError;
pub use field::{FieldType, Value};
pub use framer::{split_packet, Framer};
pub use message::{ClientMessage, Level, ServerMessage, TextMessage};
use reader::Reader;
pub use recipe::{DataPackage, Recipe, RecipeEntry};
