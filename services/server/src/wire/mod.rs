//! Conversions between the wire (`holoplan_proto::pb`) and the domain (planner, kortex) types:
//! the one place where pb meets domain (ARCHITECTURE.md, "Crates"). Checks of what a client
//! sends name the field by its proto path ([`holoplan_proto::convert::FieldPath`]).

pub(crate) mod calibration;
pub(crate) mod model;
pub(crate) mod plan;
pub(crate) mod robot;
pub(crate) mod scene;
