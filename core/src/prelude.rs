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

/// `a` then `b` as one array, in a `const` (e.g. a suite's items followed by another's).
/// `K` must be `N + M`; a wrong `K` fails when the constant is evaluated, at compile time.
pub const fn concat<T: Copy, const N: usize, const M: usize, const K: usize>(a: [T; N], b: [T; M]) -> [T; K] {
    assert!(N + M == K && K > 0, "concat: the output length must be the sum of the inputs'");
    let mut out = if N > 0 { [a[0]; K] } else { [b[0]; K] };
    let mut i = 0;
    while i < M {
        out[N + i] = b[i];
        i += 1;
    }
    let mut j = 0;
    while j < N {
        out[j] = a[j];
        j += 1;
    }
    out
}
