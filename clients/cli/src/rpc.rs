//! The connection to a holoplan server and how its errors reach the operator.
//!
//! Every command goes through [`connect`]; an RPC failure keeps its [`tonic::Status`] in the
//! error chain so that `main` can print the gRPC code by its canonical name and the server's
//! message, which names the offending field (`motion_threshold_m: must be > 0`).

use std::time::Duration;

use anyhow::Context as _;
use holoplan_proto::pb::holo_plan_client::HoloPlanClient;
use tonic::{Code, Status, transport::Channel};

/// The client type every command uses.
pub type Client = HoloPlanClient<Channel>;

/// How long to wait for the TCP/HTTP2 connection before giving up.
const CONNECT_TIMEOUT: Duration = Duration::from_secs(5);

/// Connects to `server` (`http://host:port`).
pub async fn connect(server: &str) -> anyhow::Result<Client> {
    let endpoint = Channel::from_shared(server.to_owned())
        .with_context(|| format!("--server {server:?}: not a valid URL"))?
        .connect_timeout(CONNECT_TIMEOUT);
    let channel = endpoint
        .connect()
        .await
        .with_context(|| format!("cannot connect to {server}"))?;
    Ok(HoloPlanClient::new(channel))
}

/// The canonical name of a gRPC code, as in the gRPC spec (`INVALID_ARGUMENT`).
pub fn code_name(code: Code) -> &'static str {
    match code {
        Code::Ok => "OK",
        Code::Cancelled => "CANCELLED",
        Code::Unknown => "UNKNOWN",
        Code::InvalidArgument => "INVALID_ARGUMENT",
        Code::DeadlineExceeded => "DEADLINE_EXCEEDED",
        Code::NotFound => "NOT_FOUND",
        Code::AlreadyExists => "ALREADY_EXISTS",
        Code::PermissionDenied => "PERMISSION_DENIED",
        Code::ResourceExhausted => "RESOURCE_EXHAUSTED",
        Code::FailedPrecondition => "FAILED_PRECONDITION",
        Code::Aborted => "ABORTED",
        Code::OutOfRange => "OUT_OF_RANGE",
        Code::Unimplemented => "UNIMPLEMENTED",
        Code::Internal => "INTERNAL",
        Code::Unavailable => "UNAVAILABLE",
        Code::DataLoss => "DATA_LOSS",
        Code::Unauthenticated => "UNAUTHENTICATED",
    }
}

/// The gRPC status at the root of an error chain, if the failure was an RPC's.
pub fn status_of(error: &anyhow::Error) -> Option<&Status> {
    error.chain().find_map(|e| e.downcast_ref::<Status>())
}

/// Names an RPC in an error: `CreateSession failed`.
pub fn failed(rpc: &'static str) -> impl FnOnce() -> String {
    move || format!("{rpc} failed")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn status_is_found_under_context() {
        let err = anyhow::Error::new(Status::invalid_argument("label: at most 256 bytes"))
            .context("CreateSession failed");
        let status = status_of(&err).unwrap();
        assert_eq!(code_name(status.code()), "INVALID_ARGUMENT");
        assert_eq!(status.message(), "label: at most 256 bytes");
        assert!(status_of(&anyhow::anyhow!("not an rpc")).is_none());
    }

    #[test]
    fn every_code_has_its_canonical_name() {
        for i in 0..=16 {
            let code = Code::from_i32(i);
            let name = code_name(code);
            assert!(name.chars().all(|c| c.is_ascii_uppercase() || c == '_'));
        }
        assert_eq!(code_name(Code::FailedPrecondition), "FAILED_PRECONDITION");
    }
}
