//! The core's scalar and pose types and the validation of quaternions on entry: those of the
//! leaf crate `holoplan-math`, which the wire and the driver share, re-exported so the core
//! has one set of types (see that crate for the conventions: `<to>_from_<from>` poses,
//! Hamilton quaternions normalised on entry).

pub use holoplan_math::*;
