//! Names every module of the crate uses: `alloc` collections and float maths that
//! work without `std` (through `libm`).
pub use alloc::borrow::ToOwned;
pub use alloc::boxed::Box;
pub use alloc::format;
pub use alloc::string::{String, ToString};
pub use alloc::vec;
pub use alloc::vec::Vec;
#[allow(unused_imports)]
pub use num_traits::Float;
