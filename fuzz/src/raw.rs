//! `#[repr(C)]` messages from and to raw bytes, as a reader finds them in shared memory.
//!
//! A subscriber of an iceoryx2 service reads whatever bytes the publisher (another
//! process, possibly not written in Rust) left in the sample. [`from_bytes`] builds a
//! message from arbitrary bytes the same way; [`Layout`] writes a message's fields at
//! their offsets into zeroed bytes (never reading padding), for the seed corpora.

use iceoryx2_bb_container::string::String as _;
use pace_drivers::api::StaticString;
use pace_drivers::protocol::{CommandMsg, StateMsg};
use pace_executive::run::bus::{GrantMsg, ProgressMsg, ProposalMsg, StepMsg, WatchdogMsg};
use pace_executive::supervise::proto::{GoalRequest, GoalResponse, ResultMsg, StatusMsg};

/// A message type for which every initialised bit pattern of `size_of::<Self>()` bytes
/// is a valid value (its fields are integers, floats, byte arrays and
/// [`StaticString`]s, whose fields are `[MaybeUninit<u8>; N]`, `u8` and `u64`).
///
/// # Safety
///
/// Implement only for types whose every field, recursively, accepts every initialised
/// bit pattern (no `bool`, `char`, enum, reference or `NonZero` field).
pub unsafe trait AnyBits: Copy {}

// SAFETY: u32, u64, f64 and `StaticString` fields only.
unsafe impl AnyBits for CommandMsg {}
// SAFETY: u32, u64 and `StaticString` fields only.
unsafe impl AnyBits for StateMsg {}
// SAFETY: u32, u64, f64 and `[u8; STATE_BYTES]` fields only.
unsafe impl AnyBits for GrantMsg {}
// SAFETY: u32 and u64 fields only.
unsafe impl AnyBits for ProgressMsg {}
// SAFETY: u32, u64, f64 and `StaticString` fields only.
unsafe impl AnyBits for ProposalMsg {}
// SAFETY: u32 and u64 fields only.
unsafe impl AnyBits for WatchdogMsg {}
// SAFETY: u32, u64, f64 and `StaticString` fields only.
unsafe impl AnyBits for StepMsg {}
// SAFETY: u32, u64 and `Utf8Text` fields (a u32 and a byte array) only.
unsafe impl AnyBits for GoalRequest {}
// SAFETY: u32, u64 and `Utf8Text` fields only.
unsafe impl AnyBits for GoalResponse {}
// SAFETY: u32, u64 and `Utf8Text` fields only.
unsafe impl AnyBits for ResultMsg {}
// SAFETY: u32, u64 and `Utf8Text` fields only.
unsafe impl AnyBits for StatusMsg {}

/// The message in the first `size_of::<T>()` bytes of `data` (zero-padded when `data`
/// is shorter).
pub fn from_bytes<T: AnyBits>(data: &[u8]) -> T {
    let mut buf = vec![0u8; size_of::<T>()];
    let n = data.len().min(buf.len());
    buf[..n].copy_from_slice(&data[..n]);
    // SAFETY: `buf` holds `size_of::<T>()` initialised bytes, every initialised bit
    // pattern is a valid `T` (`T: AnyBits`), and `read_unaligned` needs no alignment.
    unsafe { std::ptr::read_unaligned(buf.as_ptr().cast::<T>()) }
}

/// Whether a fixed-capacity text read from a message keeps the container's invariant:
/// at most `N` bytes, each printable-range ASCII and not NUL. Reads no byte past the
/// capacity.
pub fn text_ok<const N: usize>(s: &StaticString<N>) -> bool {
    s.len() <= N && s.as_bytes().iter().all(|&b| b != 0 && b < 128)
}

/// Uses a text the way the executive does (`as_str`, `Debug`, comparison), after
/// asserting its invariant (a text that breaks it makes these read out of bounds or
/// build a `&str` that is not UTF-8).
pub fn use_text<const N: usize>(what: &str, s: &StaticString<N>) {
    assert!(
        text_ok(s),
        "a decoded {what} breaks the StaticString<{N}> invariant: len {}",
        s.len()
    );
    let t = s.as_str();
    assert_eq!(t.len(), s.len());
    let _ = format!("{s:?}");
    let _ = *s == StaticString::<N>::new();
}

/// Bytes of a message written field by field at their offsets.
#[derive(Debug, Clone)]
pub struct Layout(Vec<u8>);

impl Layout {
    /// Zeroed bytes for a `T`.
    pub fn new<T>() -> Self {
        Layout(vec![0; size_of::<T>()])
    }

    /// Writes `bytes` at `offset`.
    pub fn put(&mut self, offset: usize, bytes: &[u8]) -> &mut Self {
        self.0[offset..offset + bytes.len()].copy_from_slice(bytes);
        self
    }

    /// Writes a `StaticString<N>` at `offset` (`#[repr(C)]`: the data, the terminator at
    /// `N`, the `u64` length last).
    pub fn text<const N: usize>(&mut self, offset: usize, s: &StaticString<N>) -> &mut Self {
        let size = size_of::<StaticString<N>>();
        assert_eq!(size, (N + 1).next_multiple_of(8) + 8, "StaticString layout");
        let b = s.as_bytes();
        self.put(offset, b);
        self.put(offset + b.len(), &[0]);
        self.put(offset + N, &[0]);
        self.put(offset + size - 8, &(b.len() as u64).to_ne_bytes())
    }

    /// The bytes.
    pub fn into_bytes(self) -> Vec<u8> {
        self.0
    }
}

/// Writes the listed fields of `$msg` (a `$ty`) with `to_ne_bytes`.
#[macro_export]
macro_rules! put_fields {
    ($layout:expr, $ty:ty, $msg:expr, $($field:ident),+ $(,)?) => {
        $( $layout.put(core::mem::offset_of!($ty, $field), &$msg.$field.to_ne_bytes()); )+
    };
}
