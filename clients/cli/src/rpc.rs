//! The connection to a holoplan server and how its errors reach the operator.
//!
//! Every command goes through [`connect`]; an RPC failure keeps its [`tonic::Status`] in the
//! error chain so that `main` can print the gRPC code by its canonical name and the server's
//! message, which names the offending field (`motion_threshold_m: must be > 0`).

use std::time::Duration;

use anyhow::Context as _;
use holoplan_proto::pb::holo_plan_client::HoloPlanClient;
use tonic::{
    Code, Request, Status,
    metadata::{Ascii, MetadataValue},
    service::{Interceptor, interceptor::InterceptedService},
    transport::Channel,
};

/// The client type every command uses.
pub type Client = HoloPlanClient<InterceptedService<Channel, OperatorToken>>;

/// Adds `authorization: Bearer <token>` to every call when the operator has a token (the
/// server needs it on robot-moving RPCs when it was started with one).
#[derive(Debug, Clone, Default)]
pub struct OperatorToken(Option<MetadataValue<Ascii>>);

impl OperatorToken {
    /// No token.
    pub fn none() -> Self {
        Self(None)
    }

    /// The header for `token` (surrounding whitespace, as left by a file's newline, is dropped).
    pub fn new(token: &str) -> anyhow::Result<Self> {
        let token = token.trim();
        anyhow::ensure!(!token.is_empty(), "operator token: must not be empty");
        let value = format!("Bearer {token}")
            .parse()
            .map_err(|_| anyhow::anyhow!("operator token: must be printable ASCII"))?;
        Ok(Self(Some(value)))
    }

    /// The token from `HOLOPLAN_TOKEN` or the first line of `file` (not both), if either.
    pub fn from_env_or_file(
        env: Option<String>,
        file: Option<&std::path::Path>,
    ) -> anyhow::Result<Self> {
        match (env, file) {
            (Some(_), Some(_)) => {
                anyhow::bail!("operator token: give HOLOPLAN_TOKEN or --token-file, not both")
            }
            (Some(token), None) => Self::new(&token),
            (None, Some(path)) => {
                let text = std::fs::read_to_string(path)
                    .with_context(|| format!("--token-file {}", path.display()))?;
                Self::new(text.lines().next().unwrap_or_default())
            }
            (None, None) => Ok(Self::none()),
        }
    }
}

impl Interceptor for OperatorToken {
    fn call(&mut self, mut request: Request<()>) -> Result<Request<()>, Status> {
        if let Some(value) = &self.0 {
            request
                .metadata_mut()
                .insert("authorization", value.clone());
        }
        Ok(request)
    }
}

/// How long to wait for the TCP/HTTP2 connection before giving up.
const CONNECT_TIMEOUT: Duration = Duration::from_secs(5);

/// Connects to `server` (`http://host:port`), sending `token` with every call.
pub async fn connect(server: &str, token: OperatorToken) -> anyhow::Result<Client> {
    let endpoint = Channel::from_shared(server.to_owned())
        .with_context(|| format!("--server {server:?}: not a valid URL"))?
        .connect_timeout(CONNECT_TIMEOUT);
    let channel = endpoint
        .connect()
        .await
        .with_context(|| format!("cannot connect to {server}"))?;
    Ok(HoloPlanClient::with_interceptor(channel, token))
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
    fn the_token_travels_as_a_bearer_header() {
        let mut token = OperatorToken::new("s3cret\n").unwrap();
        let request = token.call(Request::new(())).unwrap();
        assert_eq!(
            request.metadata().get("authorization").unwrap(),
            "Bearer s3cret"
        );
        let request = OperatorToken::none().call(Request::new(())).unwrap();
        assert!(request.metadata().get("authorization").is_none());
        assert!(OperatorToken::new("  ").is_err());
        assert!(OperatorToken::new("caf\u{e9}").is_err());
    }

    #[test]
    fn the_token_comes_from_the_environment_or_a_file() {
        let dir = tempfile::tempdir().unwrap();
        let file = dir.path().join("token");
        std::fs::write(&file, "t0k\nignored\n").unwrap();
        let mut t = OperatorToken::from_env_or_file(None, Some(&file)).unwrap();
        let request = t.call(Request::new(())).unwrap();
        assert_eq!(
            request.metadata().get("authorization").unwrap(),
            "Bearer t0k"
        );
        assert!(OperatorToken::from_env_or_file(Some("a".into()), Some(&file)).is_err());
        assert!(
            OperatorToken::from_env_or_file(None, None)
                .unwrap()
                .0
                .is_none()
        );
        let missing = dir.path().join("missing");
        assert!(OperatorToken::from_env_or_file(None, Some(&missing)).is_err());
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
