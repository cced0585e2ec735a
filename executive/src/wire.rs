//! Wire codes: the one way an executive enum becomes a `u32` in a `#[repr(C)]` message
//! and a string in a trace, and back.
//!
//! [`wire_enum!`] declares a `#[repr(u32)]` enum together with its `TryFrom<u32>`, its
//! `as_str` (the trace and summary spelling, also its serde name) and `ALL`, so the three
//! spellings of a variant sit on one line and cannot disagree. A code that names no
//! variant is an [`UnknownCode`] error, never a default.

/// A wire code that names no variant of `what` (a newer or corrupt writer): counted by
/// the reader as a decode error.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
#[error("unknown {what} code {code}")]
pub struct UnknownCode {
    /// The enum that was decoded.
    pub what: &'static str,
    /// The code read.
    pub code: u32,
}

/// Declares a wire enum: `Variant = code => "name"` per line.
macro_rules! wire_enum {
    (
        $(#[$meta:meta])*
        pub enum $name:ident {
            $( $(#[$vmeta:meta])* $variant:ident = $code:literal => $text:literal ),+ $(,)?
        }
    ) => {
        $(#[$meta])*
        #[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
        #[repr(u32)]
        pub enum $name {
            $( $(#[$vmeta])* #[serde(rename = $text)] $variant = $code ),+
        }

        impl $name {
            /// Every variant, in declaration order.
            pub const ALL: &'static [$name] = &[$($name::$variant),+];

            /// The wire code.
            pub const fn code(self) -> u32 {
                self as u32
            }

            /// The name used in traces, summaries and serde.
            pub const fn as_str(self) -> &'static str {
                match self {
                    $($name::$variant => $text),+
                }
            }
        }

        impl TryFrom<u32> for $name {
            type Error = $crate::wire::UnknownCode;
            fn try_from(code: u32) -> Result<Self, Self::Error> {
                match code {
                    $($code => Ok($name::$variant),)+
                    _ => Err($crate::wire::UnknownCode { what: stringify!($name), code }),
                }
            }
        }

        impl core::fmt::Display for $name {
            fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
                f.write_str(self.as_str())
            }
        }
    };
}
pub(crate) use wire_enum;

#[cfg(test)]
pub(crate) fn assert_round_trips<T>(all: &[T], code: fn(T) -> u32, name: fn(T) -> &'static str)
where
    T: Copy + PartialEq + core::fmt::Debug + TryFrom<u32, Error = UnknownCode> + serde::Serialize,
{
    let mut names = std::collections::HashSet::new();
    for &v in all {
        assert_eq!(T::try_from(code(v)), Ok(v), "{v:?}");
        assert!(names.insert(name(v)), "two variants named {}", name(v));
        assert_eq!(
            serde_json::to_value(v).unwrap(),
            serde_json::Value::from(name(v))
        );
    }
    let unused = (0..64)
        .find(|c| all.iter().all(|&v| code(v) != *c))
        .unwrap();
    assert!(T::try_from(unused).is_err());
}
