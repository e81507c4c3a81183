//! Why bytes did not decode.
use super::*;

/// Why bytes are not a valid packet.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum DecodeError {
    /// More bytes are needed (`needed` in all, header included, when known).
    Incomplete {
        needed: usize,
    },
    /// The size field is below the header size: the stream cannot be re-synchronised.
    BadSize(u16),
    /// A packet type byte this protocol does not have.
    UnknownType(u8),
    /// The payload of a packet type has the wrong length.
    BadLength {
        kind: u8,
        len: usize,
    },
    /// A string is not UTF-8.
    NotUtf8,
    /// A variable name list is empty or holds an empty or non-printable name.
    BadName,
    /// A recipe reply names a type this protocol does not have.
    UnknownFieldType(String),
    /// A `BOOL` byte other than 0 or 1.
    BadBool(u8),
    /// A text message level above 3.
    BadLevel(u8),
    /// The frequency is not a finite positive number.
    BadFrequency,
    /// A data package for a recipe id that was not set up.
    UnknownRecipe(u8),
    /// A data package whose payload does not fit its recipe.
    PayloadLength {
        expected: usize,
        got: usize,
    },
    /// Values given to [`Recipe::pack`] do not match the recipe.
    RecipeMismatch {
        expected: usize,
        got: usize,
    },
    WrongFieldType {
        index: usize,
        expected: &'static str,
        got: &'static str,
    },
    /// The packet would exceed 65,535 bytes.
    TooLong(usize),
}

impl fmt::Display for DecodeError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::Incomplete { needed } => write!(f, "incomplete packet ({needed} bytes needed)"),
            Self::BadSize(s) => write!(f, "packet size {s} is below the 3-byte header"),
            Self::UnknownType(t) => write!(f, "unknown packet type 0x{t:02x}"),
            Self::BadLength { kind, len } => {
                write!(f, "packet '{}' has a {len}-byte payload, which is not valid", *kind as char)
            }
            Self::NotUtf8 => write!(f, "a string is not UTF-8"),
            Self::BadName => write!(f, "a variable list is empty or holds an empty or non-printable name"),
            Self::UnknownFieldType(s) => write!(f, "unknown field type '{s}'"),
            Self::BadBool(b) => write!(f, "BOOL field holds {b}, not 0 or 1"),
            Self::BadLevel(l) => write!(f, "text message level {l} is not 0-3"),
            Self::BadFrequency => write!(f, "output frequency is not a finite positive number"),
            Self::UnknownRecipe(id) => write!(f, "data package for recipe {id}, which was not set up"),
            Self::PayloadLength { expected, got } => {
                write!(f, "data package has {got} payload bytes, its recipe needs {expected}")
            }
            Self::RecipeMismatch { expected, got } => write!(f, "{got} values for a recipe of {expected} fields"),
            Self::WrongFieldType { index, expected, got } => {
                write!(f, "field {index} is {got}, the recipe says {expected}")
            }
            Self::TooLong(n) => write!(f, "packet of {n} bytes exceeds 65535"),
        }
    }
}
