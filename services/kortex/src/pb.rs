//! Prost structs for the Kortex messages this crate speaks, compiled from `proto/kinova/*.proto`
//! (written from the protocol facts: names and field numbers). Shared by the client and the
//! simulator server; the framing and header codecs are not.

#![allow(missing_docs, unreachable_pub, clippy::all, clippy::pedantic)]

include!(concat!(env!("OUT_DIR"), "/kortex_pb.rs"));
