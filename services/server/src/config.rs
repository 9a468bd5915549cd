//! The server's configuration: parsed from flags and environment by the binary, validated here
//! with every error reported at once.

use std::{net::SocketAddr, path::PathBuf, time::Duration};

use serde::{Deserialize, Serialize};

use crate::limits::{CallLimits, Limits};

/// Which robot the server drives.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub enum RobotSpec {
    /// The embedded simulated arm (the default; no robot needed).
    Sim,
    /// A Kinova arm through its Kortex TCP API.
    Kortex {
        /// Host name or address.
        host: String,
        /// TCP port (10000 by default).
        port: u16,
    },
}

impl RobotSpec {
    /// The spec as the operator writes it: `sim` or `kortex://HOST:PORT`.
    pub fn to_uri(&self) -> String {
        match self {
            Self::Sim => "sim".to_owned(),
            Self::Kortex { host, port } => format!("kortex://{host}:{port}"),
        }
    }
}

/// The Kortex API's TCP port.
pub const KORTEX_DEFAULT_PORT: u16 = 10000;

/// Parses `sim` or `kortex://HOST[:PORT]`.
pub fn parse_robot(text: &str) -> Result<RobotSpec, String> {
    if text == "sim" {
        return Ok(RobotSpec::Sim);
    }
    let Some(rest) = text.strip_prefix("kortex://") else {
        return Err(format!(
            "robot {text:?}: expected `sim` or `kortex://HOST[:PORT]`"
        ));
    };
    // `[v6addr]:port`, `host:port` or `host`.
    let (host, port_text) = if let Some(after) = rest.strip_prefix('[') {
        let Some((h, tail)) = after.split_once(']') else {
            return Err(format!("robot {text:?}: unclosed [ in host"));
        };
        (h, tail.strip_prefix(':'))
    } else {
        match rest.split_once(':') {
            Some((h, p)) => (h, Some(p)),
            None => (rest, None),
        }
    };
    let port = match port_text {
        None => KORTEX_DEFAULT_PORT,
        Some(p) => match p.parse::<u16>() {
            Ok(port) if port > 0 => port,
            _ => return Err(format!("robot {text:?}: port {p:?} must be in 1..=65535")),
        },
    };
    if host.is_empty() || host.contains('/') {
        return Err(format!("robot {text:?}: missing or malformed host"));
    }
    Ok(RobotSpec::Kortex {
        host: host.to_owned(),
        port,
    })
}

/// Splits `kortex://USER:PASSWORD@HOST[:PORT]` into the user info and the URL without it; any
/// other text comes back whole.
pub fn split_robot_userinfo(text: &str) -> (Option<&str>, String) {
    match text
        .strip_prefix("kortex://")
        .and_then(|rest| rest.rsplit_once('@'))
    {
        Some((userinfo, host)) => (Some(userinfo), format!("kortex://{host}")),
        None => (None, text.to_owned()),
    }
}

/// The configuration as the operator typed it (flags or environment), before validation.
#[derive(Debug, Clone, Default)]
pub struct RawConfig {
    /// `--listen` / `HOLOPLAN_LISTEN`.
    pub listen: String,
    /// `--sessions-dir` / `HOLOPLAN_SESSIONS_DIR`.
    pub sessions_dir: String,
    /// `--robot` / `HOLOPLAN_ROBOT`.
    pub robot: String,
    /// `HOLOPLAN_TOKEN`: the operator token (robot-moving RPCs need it when set).
    pub token: Option<String>,
    /// `--token-file`: a file holding the operator token (first line).
    pub token_file: Option<String>,
    /// `--insecure`: allow a non-loopback address without a token or TLS.
    pub insecure: bool,
    /// `--tls-cert` / `HOLOPLAN_TLS_CERT`: the server's PEM certificate chain.
    pub tls_cert: Option<String>,
    /// `--tls-key` / `HOLOPLAN_TLS_KEY`: the PEM private key of that certificate.
    pub tls_key: Option<String>,
    /// `--allow-origin` (repeatable): with a token configured, the only origins gRPC-Web CORS
    /// allows (none by default).
    pub allow_origins: Vec<String>,
    /// `--keepalive-interval-ms`: HTTP/2 keepalive ping period (default 1000).
    pub keepalive_interval_ms: Option<u64>,
    /// `--keepalive-timeout-ms`: a ping unanswered this long closes the connection (default 2000).
    pub keepalive_timeout_ms: Option<u64>,
    /// `--heartbeat-timeout-ms`: how long an execution that needs heartbeats may go without one
    /// (default 3000).
    pub heartbeat_timeout_ms: Option<u64>,
    /// `--sessions-max-bytes`: the sessions directory's quota (default 10 GiB).
    pub sessions_max_bytes: Option<u64>,
    /// `--sessions-rotate`: past the quota, delete the oldest closed recordings to make room.
    pub sessions_rotate: bool,
    /// `--sim-speed`: the embedded simulated arm's trajectory seconds per second (default 1).
    pub sim_speed: Option<f64>,
}

/// The server's TLS identity, read from `--tls-cert` and `--tls-key` at start-up so a missing or
/// unreadable file refuses to start instead of failing on the first connection.
#[derive(Clone)]
pub struct TlsIdentity {
    /// The PEM certificate chain.
    pub cert_pem: Vec<u8>,
    /// The PEM private key.
    pub key_pem: Vec<u8>,
}

impl TlsIdentity {
    /// tonic's (rustls) server configuration for this identity.
    pub fn server_config(&self) -> tonic::transport::ServerTlsConfig {
        tonic::transport::ServerTlsConfig::new().identity(tonic::transport::Identity::from_pem(
            &self.cert_pem,
            &self.key_pem,
        ))
    }
}

impl std::fmt::Debug for TlsIdentity {
    // The key never reaches a log.
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("TlsIdentity")
            .field("cert_pem_bytes", &self.cert_pem.len())
            .finish_non_exhaustive()
    }
}

/// The validated configuration. It serializes into each recording's metadata (fields that do
/// not change any response are skipped) and deserializes back from it for a replay.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Config {
    /// Where to listen (used by the binary to bind; `run` takes a bound listener). Not recorded:
    /// it does not change any response.
    #[serde(skip, default = "unspecified_listen")]
    pub listen: SocketAddr,
    /// Where session recordings go (never the golden `recordings/`). Not recorded.
    #[serde(skip)]
    pub sessions_dir: PathBuf,
    /// The id the next CreateSession gets instead of a random one: a replay re-creates the
    /// recorded session under its recorded id. Never set by flags; not recorded.
    #[serde(skip)]
    pub forced_session_id: Option<String>,
    /// Whether sessions are recorded.
    pub record_sessions: bool,
    /// Where recordings' log times come from.
    pub record_clock: RecordClock,
    /// Threads for planning candidates in parallel (results never depend on it).
    pub planning_threads: usize,
    /// Fraction of the joint velocity and acceleration limits a solved trajectory may use when
    /// the request does not say, in (0, 1].
    pub speed_fraction: f64,
    /// The robot.
    pub robot: RobotSpec,
    /// Request limits.
    pub limits: Limits,
    /// The operator token robot-moving RPCs need, if any. Never recorded.
    #[serde(skip)]
    pub operator_token: Option<String>,
    /// The Kortex robot login (from the robot URL's `USER:PASSWORD@`, else
    /// `HOLOPLAN_KORTEX_USER` / `HOLOPLAN_KORTEX_PASSWORD`, else admin/admin). Never recorded,
    /// never printed (its `Debug` redacts the password).
    #[serde(skip)]
    pub kortex_credentials: holoplan_kortex::KortexCredentials,
    /// TLS (rustls) for every connection, if configured. Never recorded.
    #[serde(skip)]
    pub tls: Option<TlsIdentity>,
    /// With an operator token, the origins gRPC-Web CORS allows (none by default); without a
    /// token CORS is permissive (loopback or `--insecure` only). Not recorded.
    #[serde(skip)]
    pub allowed_origins: Vec<String>,
    /// HTTP/2 keepalive: a ping every `interval`, the connection closed when one is not
    /// answered within `timeout` (a headset that dropped off the network is noticed). Not
    /// recorded.
    #[serde(skip)]
    pub keepalive: Keepalive,
    /// How long an execution that needs heartbeats (every gRPC-Web one, and any Execute that
    /// asks) may go without one before the arm is stopped; Heartbeat answers it. Recorded
    /// (older recordings, without it, had the default).
    #[serde(with = "duration_s", default = "default_heartbeat_timeout")]
    pub heartbeat_timeout: Duration,
    /// Whether a missing heartbeat stops the arm: false only in a replay, whose calls do not
    /// keep their recorded pace. Not recorded.
    #[serde(skip, default = "enforced")]
    pub heartbeats_enforced: bool,
    /// CreateSession is refused (RESOURCE_EXHAUSTED) while the sessions directory holds this
    /// many bytes or more (default 10 GiB). Not recorded.
    #[serde(skip, default = "default_sessions_max_bytes")]
    pub sessions_max_bytes: u64,
    /// Past the quota, delete the oldest closed recordings instead of refusing (never by
    /// default: recordings are data). Not recorded.
    #[serde(skip)]
    pub sessions_rotate: bool,
    /// The embedded simulated arm's speed: trajectory seconds per elapsed second (1 = real
    /// time), for rehearsals and tests that need not wait out real motions. Not recorded: a
    /// replay answers from the recorded robot, whatever its pace was.
    #[serde(skip, default = "real_time")]
    pub sim_speed_factor: f64,
    /// Limits on calls in flight and their duration (the tower stack). Not recorded: they shape
    /// load, and a deadline that cut a plan short is recorded as its iteration counts.
    #[serde(skip)]
    pub calls: CallLimits,
    /// A session unused for this long is closed (its recording finished).
    #[serde(with = "duration_s")]
    pub session_idle_timeout: Duration,
    /// How often idle sessions are looked for.
    #[serde(with = "duration_s")]
    pub idle_sweep_period: Duration,
    /// How long an Execute may keep the arm moving after its client went away (stream dropped
    /// or no longer read) before the robot is stopped.
    #[serde(with = "duration_s")]
    pub execution_watchdog: Duration,
}

/// HTTP/2 keepalive settings (see [`Config::keepalive`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Keepalive {
    /// Ping period.
    pub interval: Duration,
    /// How long a ping may go unanswered.
    pub timeout: Duration,
}

impl Default for Keepalive {
    fn default() -> Self {
        Self {
            interval: Duration::from_secs(1),
            timeout: Duration::from_secs(2),
        }
    }
}

/// HTTP/2 streams one connection may have open at once.
pub const MAX_CONCURRENT_STREAMS: u32 = 100;

/// The sessions directory's default quota: 10 GiB.
pub const DEFAULT_SESSIONS_MAX_BYTES: u64 = 10 * 1024 * 1024 * 1024;

/// The default heartbeat timeout: 3 s, three missed heartbeats of a 1 Hz client.
pub const DEFAULT_HEARTBEAT_TIMEOUT: Duration = Duration::from_secs(3);

fn default_heartbeat_timeout() -> Duration {
    DEFAULT_HEARTBEAT_TIMEOUT
}

/// The fastest `--sim-speed`: a rehearsal at 100 times real time still streams progress.
pub const MAX_SIM_SPEED: f64 = 100.0;

fn real_time() -> f64 {
    1.0
}

fn enforced() -> bool {
    true
}

fn default_sessions_max_bytes() -> u64 {
    DEFAULT_SESSIONS_MAX_BYTES
}

fn unspecified_listen() -> SocketAddr {
    SocketAddr::from(([127, 0, 0, 1], 0))
}

mod duration_s {
    use serde::{Deserialize, Deserializer, Serializer};
    use std::time::Duration;

    pub(super) fn serialize<S: Serializer>(d: &Duration, s: S) -> Result<S::Ok, S::Error> {
        s.serialize_f64(d.as_secs_f64())
    }

    pub(super) fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<Duration, D::Error> {
        let seconds = f64::deserialize(d)?;
        Duration::try_from_secs_f64(seconds).map_err(serde::de::Error::custom)
    }
}

impl Config {
    /// A configuration with every default, listening on `listen`, recording into
    /// `sessions_dir`.
    pub fn new(listen: SocketAddr, sessions_dir: PathBuf) -> Self {
        Self {
            listen,
            sessions_dir,
            forced_session_id: None,
            record_sessions: true,
            record_clock: RecordClock::Wall,
            planning_threads: std::thread::available_parallelism().map_or(2, |n| n.get()),
            speed_fraction: 0.8,
            robot: RobotSpec::Sim,
            limits: Limits::default(),
            operator_token: None,
            kortex_credentials: holoplan_kortex::KortexCredentials::default(),
            tls: None,
            allowed_origins: Vec::new(),
            keepalive: Keepalive::default(),
            heartbeat_timeout: DEFAULT_HEARTBEAT_TIMEOUT,
            heartbeats_enforced: true,
            sessions_max_bytes: DEFAULT_SESSIONS_MAX_BYTES,
            sessions_rotate: false,
            sim_speed_factor: 1.0,
            calls: CallLimits::default(),
            session_idle_timeout: Duration::from_secs(30 * 60),
            idle_sweep_period: Duration::from_secs(10),
            execution_watchdog: Duration::from_secs(1),
        }
    }

    /// Validates what the operator typed, reporting every problem at once.
    pub fn from_raw(raw: &RawConfig) -> Result<Self, ConfigErrors> {
        let mut errors = Vec::new();
        let listen = raw
            .listen
            .parse::<SocketAddr>()
            .map_err(|_| {
                errors.push(format!(
                    "listen {:?}: expected an address like 127.0.0.1:50051",
                    raw.listen
                ))
            })
            .ok();
        let sessions_dir = PathBuf::from(&raw.sessions_dir);
        if raw.sessions_dir.is_empty() {
            errors.push("sessions-dir: must not be empty".to_owned());
        } else if sessions_dir.file_name().is_some_and(|n| n == "recordings") {
            errors.push(format!(
                "sessions-dir {:?}: must not be the golden recordings/ folder",
                raw.sessions_dir
            ));
        }
        // The login comes off the URL first, so no error message can echo the password.
        let (userinfo, robot_text) = split_robot_userinfo(&raw.robot);
        let robot = parse_robot(&robot_text).map_err(|e| errors.push(e)).ok();
        let kortex_credentials =
            holoplan_kortex::KortexCredentials::resolve(userinfo, |name| std::env::var(name).ok())
                .map_err(|e| errors.push(e.to_string()))
                .ok();
        let token = match (&raw.token, &raw.token_file) {
            (Some(_), Some(_)) => {
                errors.push("token: give HOLOPLAN_TOKEN or --token-file, not both".to_owned());
                None
            }
            (Some(t), None) => Some(t.trim().to_owned()),
            (None, Some(path)) => match std::fs::read_to_string(path) {
                Ok(text) => Some(text.lines().next().unwrap_or("").trim().to_owned()),
                Err(e) => {
                    errors.push(format!("token-file {path:?}: {e}"));
                    None
                }
            },
            (None, None) => None,
        };
        if token.as_deref() == Some("") {
            errors.push("token: must not be empty".to_owned());
        }
        let tls = read_tls(raw, &mut errors);
        if let Some(addr) = listen {
            // Without a token anyone who can reach the port may move the arm; without TLS the
            // token travels in clear text. Beyond loopback both are needed (`--insecure`
            // overrides); the error names what is missing.
            let mut missing = Vec::new();
            if token.is_none() && raw.token.is_none() && raw.token_file.is_none() {
                missing.push("an operator token (HOLOPLAN_TOKEN or --token-file)");
            }
            if tls.is_none() && raw.tls_cert.is_none() && raw.tls_key.is_none() {
                missing.push("TLS (--tls-cert and --tls-key)");
            }
            if !addr.ip().is_loopback() && !missing.is_empty() && !raw.insecure {
                errors.push(format!(
                    "listen {addr}: serving beyond this machine needs both an operator token and \
                     TLS; missing {}; pass --insecure to serve without them",
                    missing.join(" and ")
                ));
            }
        }
        let allowed_origins = check_origins(&raw.allow_origins, &mut errors);
        let keepalive = Keepalive {
            interval: raw
                .keepalive_interval_ms
                .map_or(Keepalive::default().interval, Duration::from_millis),
            timeout: raw
                .keepalive_timeout_ms
                .map_or(Keepalive::default().timeout, Duration::from_millis),
        };
        if keepalive.interval.is_zero() {
            errors.push("keepalive-interval-ms: must be > 0".to_owned());
        }
        if keepalive.timeout.is_zero() {
            errors.push("keepalive-timeout-ms: must be > 0".to_owned());
        }
        let heartbeat_timeout = raw
            .heartbeat_timeout_ms
            .map_or(DEFAULT_HEARTBEAT_TIMEOUT, Duration::from_millis);
        if !(Duration::from_millis(100)..=Duration::from_secs(60)).contains(&heartbeat_timeout) {
            errors.push(format!(
                "heartbeat-timeout-ms: must be in 100..=60000, got {}",
                heartbeat_timeout.as_millis()
            ));
        }
        let sim_speed_factor = raw.sim_speed.unwrap_or(1.0);
        if !(sim_speed_factor > 0.0 && sim_speed_factor <= MAX_SIM_SPEED) {
            errors.push(format!(
                "sim-speed: must be in (0, {MAX_SIM_SPEED}], got {sim_speed_factor}"
            ));
        }
        if raw.sim_speed.is_some() && !matches!(robot, Some(RobotSpec::Sim)) {
            errors.push(
                "sim-speed: applies to the embedded simulated arm (--robot sim) only".to_owned(),
            );
        }
        match (listen, robot, kortex_credentials) {
            (Some(listen), Some(robot), Some(kortex_credentials)) if errors.is_empty() => {
                let mut config = Self::new(listen, sessions_dir);
                config.robot = robot;
                config.kortex_credentials = kortex_credentials;
                config.operator_token = token;
                config.tls = tls;
                config.allowed_origins = allowed_origins;
                config.keepalive = keepalive;
                config.heartbeat_timeout = heartbeat_timeout;
                config.sessions_max_bytes =
                    raw.sessions_max_bytes.unwrap_or(DEFAULT_SESSIONS_MAX_BYTES);
                config.sessions_rotate = raw.sessions_rotate;
                config.sim_speed_factor = sim_speed_factor;
                Ok(config)
            }
            _ => Err(ConfigErrors(errors)),
        }
    }
}

/// Checks `--allow-origin` values: `scheme://host[:port]`, usable as a header value.
fn check_origins(origins: &[String], errors: &mut Vec<String>) -> Vec<String> {
    let mut good = Vec::new();
    for origin in origins {
        let well_formed = origin.split_once("://").is_some_and(|(scheme, rest)| {
            matches!(scheme, "http" | "https") && !rest.is_empty() && !rest.contains('/')
        }) && http::HeaderValue::from_str(origin).is_ok();
        if well_formed {
            good.push(origin.clone());
        } else {
            errors.push(format!(
                "allow-origin {origin:?}: expected an origin like https://headset.local:8443"
            ));
        }
    }
    good
}

/// Reads `--tls-cert` and `--tls-key` (both or neither) and checks that rustls accepts them.
fn read_tls(raw: &RawConfig, errors: &mut Vec<String>) -> Option<TlsIdentity> {
    let (cert_path, key_path) = match (&raw.tls_cert, &raw.tls_key) {
        (None, None) => return None,
        (Some(cert), Some(key)) => (cert, key),
        (Some(_), None) => {
            errors.push("tls-key: missing; --tls-cert needs --tls-key".to_owned());
            return None;
        }
        (None, Some(_)) => {
            errors.push("tls-cert: missing; --tls-key needs --tls-cert".to_owned());
            return None;
        }
    };
    let mut read = |flag: &str, path: &str| {
        std::fs::read(path)
            .map_err(|e| errors.push(format!("{flag} {path:?}: {e}")))
            .ok()
    };
    let cert_pem = read("tls-cert", cert_path);
    let key_pem = read("tls-key", key_path);
    let identity = TlsIdentity {
        cert_pem: cert_pem?,
        key_pem: key_pem?,
    };
    // rustls parses both now, so a key that does not fit or a file that is not PEM refuses to
    // start rather than failing every handshake later.
    match tonic::transport::Server::builder().tls_config(identity.server_config()) {
        Ok(_) => Some(identity),
        Err(e) => {
            let cause =
                std::error::Error::source(&e).map_or_else(|| e.to_string(), ToString::to_string);
            errors.push(format!(
                "tls-cert {cert_path:?} / tls-key {key_path:?}: not a usable certificate and key: {cause}"
            ));
            None
        }
    }
}

/// Every problem found in a configuration.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("invalid configuration:\n  {}", .0.join("\n  "))]
pub struct ConfigErrors(pub Vec<String>);

/// Where log times come from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub enum RecordClock {
    /// The wall clock (ns since the Unix epoch): what a live server uses.
    Wall,
    /// A logical clock: 1 ms per record from 0, so the same scripted session writes the same
    /// bytes (tests, golden recordings).
    Logical,
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sim_speed_is_bounded_and_for_the_simulated_arm_only() {
        let with = |robot: &str, speed: f64| {
            Config::from_raw(&RawConfig {
                sim_speed: Some(speed),
                ..raw("127.0.0.1:50051", "s", robot)
            })
        };
        assert_eq!(
            with("sim", 4.0).unwrap().sim_speed_factor.to_bits(),
            4.0f64.to_bits()
        );
        let default = Config::from_raw(&raw("127.0.0.1:50051", "s", "sim")).unwrap();
        assert_eq!(default.sim_speed_factor.to_bits(), 1.0f64.to_bits());
        for bad in [0.0, -1.0, f64::NAN, f64::INFINITY, MAX_SIM_SPEED * 2.0] {
            let e = with("sim", bad).unwrap_err().to_string();
            assert!(e.contains("sim-speed: must be in (0, 100]"), "{bad}: {e}");
        }
        let e = with("kortex://10.0.0.2", 2.0).unwrap_err().to_string();
        assert!(
            e.contains("sim-speed: applies to the embedded simulated arm"),
            "{e}"
        );
    }

    fn raw(listen: &str, dir: &str, robot: &str) -> RawConfig {
        RawConfig {
            listen: listen.into(),
            sessions_dir: dir.into(),
            robot: robot.into(),
            ..RawConfig::default()
        }
    }

    #[test]
    fn non_loopback_needs_a_token_and_tls_or_insecure() {
        let e = Config::from_raw(&raw("0.0.0.0:50051", "s", "sim")).unwrap_err();
        assert!(e.to_string().contains("--insecure"), "{e}");
        assert!(
            e.to_string()
                .contains("missing an operator token (HOLOPLAN_TOKEN or --token-file) and TLS"),
            "{e}"
        );
        let insecure = RawConfig {
            insecure: true,
            ..raw("0.0.0.0:50051", "s", "sim")
        };
        assert!(Config::from_raw(&insecure).is_ok());
        // A token alone would travel in clear text: TLS is named as missing.
        let token = RawConfig {
            token: Some("t0k".into()),
            ..raw("0.0.0.0:50051", "s", "sim")
        };
        let e = Config::from_raw(&token).unwrap_err();
        assert!(
            e.to_string()
                .contains("missing TLS (--tls-cert and --tls-key);"),
            "{e}"
        );
        assert!(!e.to_string().contains("missing an operator token"), "{e}");
        // TLS alone lets anyone who reaches the port move the arm: the token is named.
        let dir = tempfile::tempdir().unwrap();
        let (cert, key) = write_identity(dir.path());
        let tls_only = RawConfig {
            tls_cert: Some(cert.clone()),
            tls_key: Some(key.clone()),
            ..raw("0.0.0.0:50051", "s", "sim")
        };
        let e = Config::from_raw(&tls_only).unwrap_err();
        assert!(e.to_string().contains("missing an operator token"), "{e}");
        assert!(!e.to_string().contains("missing TLS"), "{e}");
        let both = RawConfig {
            token: Some("t0k".into()),
            tls_cert: Some(cert),
            tls_key: Some(key),
            ..raw("0.0.0.0:50051", "s", "sim")
        };
        assert_eq!(
            Config::from_raw(&both).unwrap().operator_token.as_deref(),
            Some("t0k")
        );
        // Loopback needs neither.
        assert!(Config::from_raw(&raw("127.0.0.1:50051", "s", "sim")).is_ok());
        let both = RawConfig {
            token: Some("a".into()),
            token_file: Some("/nonexistent".into()),
            ..raw("127.0.0.1:1", "s", "sim")
        };
        assert!(Config::from_raw(&both).is_err());
    }

    /// A self-signed certificate for localhost and its key, written into `dir`.
    fn write_identity(dir: &std::path::Path) -> (String, String) {
        let made = rcgen::generate_simple_self_signed(vec!["localhost".to_owned()]).unwrap();
        let cert = dir.join("cert.pem");
        let key = dir.join("key.pem");
        std::fs::write(&cert, made.cert.pem()).unwrap();
        std::fs::write(&key, made.key_pair.serialize_pem()).unwrap();
        (cert.display().to_string(), key.display().to_string())
    }

    #[test]
    fn tls_needs_both_files_and_names_the_missing_flag() {
        let only_cert = RawConfig {
            tls_cert: Some("c.pem".into()),
            ..raw("127.0.0.1:1", "s", "sim")
        };
        let e = Config::from_raw(&only_cert).unwrap_err();
        assert!(e.0.iter().any(|m| m.starts_with("tls-key: missing")), "{e}");
        let only_key = RawConfig {
            tls_key: Some("k.pem".into()),
            ..raw("127.0.0.1:1", "s", "sim")
        };
        let e = Config::from_raw(&only_key).unwrap_err();
        assert!(
            e.0.iter().any(|m| m.starts_with("tls-cert: missing")),
            "{e}"
        );
    }

    #[test]
    fn unreadable_or_unusable_tls_files_are_refused_each_by_its_flag() {
        let dir = tempfile::tempdir().unwrap();
        let missing = RawConfig {
            tls_cert: Some(dir.path().join("nope.pem").display().to_string()),
            tls_key: Some(dir.path().join("nokey.pem").display().to_string()),
            ..raw("127.0.0.1:1", "s", "sim")
        };
        let e = Config::from_raw(&missing).unwrap_err();
        assert_eq!(e.0.len(), 2, "{e}");
        assert!(e.0[0].starts_with("tls-cert"), "{e}");
        assert!(e.0[1].starts_with("tls-key"), "{e}");

        let garbage = dir.path().join("garbage.pem");
        std::fs::write(&garbage, "not a certificate").unwrap();
        let (_, key) = write_identity(dir.path());
        let unusable = RawConfig {
            tls_cert: Some(garbage.display().to_string()),
            tls_key: Some(key),
            ..raw("127.0.0.1:1", "s", "sim")
        };
        let e = Config::from_raw(&unusable).unwrap_err();
        assert!(e.to_string().contains("not a usable certificate"), "{e}");
    }

    #[test]
    fn origins_and_keepalive_are_checked() {
        let c = Config::from_raw(&RawConfig {
            allow_origins: vec!["https://headset.local:8443".into()],
            keepalive_interval_ms: Some(500),
            ..raw("127.0.0.1:1", "s", "sim")
        })
        .unwrap();
        assert_eq!(c.allowed_origins, ["https://headset.local:8443"]);
        assert_eq!(c.keepalive.interval, Duration::from_millis(500));
        assert_eq!(c.keepalive.timeout, Duration::from_secs(2));
        let defaults = Config::from_raw(&raw("127.0.0.1:1", "s", "sim")).unwrap();
        assert!(defaults.allowed_origins.is_empty());
        assert_eq!(defaults.keepalive, Keepalive::default());
        let e = Config::from_raw(&RawConfig {
            allow_origins: vec!["headset.local".into(), "https://a/b".into()],
            keepalive_timeout_ms: Some(0),
            ..raw("127.0.0.1:1", "s", "sim")
        })
        .unwrap_err();
        assert_eq!(e.0.len(), 3, "{e}");
        assert!(e.0[0].starts_with("allow-origin \"headset.local\""), "{e}");
        assert!(e.0[2].starts_with("keepalive-timeout-ms"), "{e}");
    }

    #[test]
    fn tls_counts_as_secure_beyond_loopback() {
        let dir = tempfile::tempdir().unwrap();
        let (cert, key) = write_identity(dir.path());
        let tls = RawConfig {
            tls_cert: Some(cert),
            tls_key: Some(key),
            token: Some("t0k".into()),
            ..raw("0.0.0.0:50051", "s", "sim")
        };
        let config = Config::from_raw(&tls).unwrap();
        let identity = config.tls.expect("tls configured");
        assert!(!identity.cert_pem.is_empty());
        // The key never shows in a debug print of the configuration.
        let shown = format!("{identity:?}");
        assert!(!shown.contains("PRIVATE"), "{shown}");
    }

    #[test]
    fn defaults_parse() {
        let c = Config::from_raw(&raw("127.0.0.1:50051", "./sessions", "sim")).unwrap();
        assert_eq!(c.robot, RobotSpec::Sim);
        assert_eq!(c.limits, Limits::default());
    }

    #[test]
    fn robot_uris() {
        assert_eq!(
            parse_robot("kortex://192.168.1.10").unwrap(),
            RobotSpec::Kortex {
                host: "192.168.1.10".into(),
                port: 10000
            }
        );
        assert_eq!(
            parse_robot("kortex://arm.local:10005").unwrap(),
            RobotSpec::Kortex {
                host: "arm.local".into(),
                port: 10005
            }
        );
        assert!(parse_robot("kortex://").is_err());
        assert!(parse_robot("kortex://h:0").is_err());
        assert!(parse_robot("kortex://h:99999").is_err());
        assert!(parse_robot("ros://x").is_err());
    }

    #[test]
    fn robot_credentials_come_off_the_url_and_never_show() {
        let c = Config::from_raw(&raw(
            "127.0.0.1:50051",
            "./s",
            "kortex://ops:hunter2@arm.local:10005",
        ))
        .unwrap();
        assert_eq!(
            c.robot,
            RobotSpec::Kortex {
                host: "arm.local".into(),
                port: 10005
            }
        );
        assert_eq!(c.kortex_credentials.username, "ops");
        assert_eq!(c.kortex_credentials.password, "hunter2");
        assert!(!format!("{c:?}").contains("hunter2"));
        assert!(!serde_json::to_string(&c).unwrap().contains("hunter2"));
        // A malformed URL's error does not echo the password either.
        let e = Config::from_raw(&raw("127.0.0.1:1", "./s", "kortex://ops:hunter2@")).unwrap_err();
        assert!(!e.to_string().contains("hunter2"), "{e}");
        assert_eq!(split_robot_userinfo("sim"), (None, "sim".to_owned()));
    }

    #[test]
    fn the_recorded_config_reads_back() {
        let mut c = Config::from_raw(&raw("127.0.0.1:50051", "./s", "kortex://arm:10001")).unwrap();
        c.limits.max_candidates = 7;
        c.session_idle_timeout = Duration::from_millis(1500);
        let json = serde_json::to_string(&c).unwrap();
        let back: Config = serde_json::from_str(&json).unwrap();
        assert_eq!(serde_json::to_string(&back).unwrap(), json);
        assert_eq!(back.limits.max_candidates, 7);
        assert_eq!(back.session_idle_timeout, Duration::from_millis(1500));
        assert_eq!(back.forced_session_id, None);
    }

    #[test]
    fn every_error_is_reported_at_once() {
        let e = Config::from_raw(&raw("nonsense", "recordings", "robot")).unwrap_err();
        assert_eq!(e.0.len(), 3, "{e}");
        assert!(e.to_string().contains("listen"));
        assert!(e.to_string().contains("sessions-dir"));
        assert!(e.to_string().contains("robot"));
    }
}
