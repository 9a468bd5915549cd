//! The `holoplan` Metadata record: what replay needs to rebuild the session's service (config,
//! seed, robot model) and what identifies the recording (versions, ids).

use crate::error::RecorderError;
use std::collections::BTreeMap;

/// Version of this recording layout, in the header's library string and the metadata.
pub const FORMAT_VERSION: u32 = 4;

/// Name of the session Metadata record.
pub const METADATA_NAME: &str = "holoplan";

/// Name of the Metadata record a recorder writes when records were lost (queue full): its keys
/// are `dropped_records` and `reason`. A recording holding one is not replayable.
pub const FAULT_METADATA_NAME: &str = "holoplan.fault";

/// The session description recorded in the `holoplan` Metadata record.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct SessionMetadata {
    /// The server's version (`CARGO_PKG_VERSION`).
    pub server_version: String,
    /// The commit the server was built from (empty when unknown).
    pub git_commit: String,
    /// The effective server configuration as JSON.
    pub effective_config: String,
    /// The session seed.
    pub session_seed: u64,
    /// Digest of the robot model the session planned with.
    pub robot_model_digest: String,
    /// The session id (also the file name's id).
    pub session_id: String,
    /// The recording layout version ([`FORMAT_VERSION`] when written by this crate).
    pub format_version: u32,
}

impl SessionMetadata {
    /// The record's key/value map (keys sorted, as MCAP stores them).
    pub fn to_map(&self) -> BTreeMap<String, String> {
        [
            ("server_version", self.server_version.clone()),
            ("git_commit", self.git_commit.clone()),
            ("effective_config", self.effective_config.clone()),
            ("session_seed", self.session_seed.to_string()),
            ("robot_model_digest", self.robot_model_digest.clone()),
            ("session_id", self.session_id.clone()),
            ("format_version", self.format_version.to_string()),
        ]
        .into_iter()
        .map(|(k, v)| (k.to_owned(), v))
        .collect()
    }

    /// Parses the record's map; every key must be present, numbers decimal, config valid JSON.
    pub fn from_map(map: &BTreeMap<String, String>) -> Result<Self, RecorderError> {
        let get = |key: &'static str| {
            map.get(key)
                .cloned()
                .ok_or(RecorderError::MissingMetadata { key })
        };
        let number = |key: &'static str| -> Result<u64, RecorderError> {
            let value = get(key)?;
            value
                .parse()
                .map_err(|e: std::num::ParseIntError| RecorderError::BadMetadata {
                    key,
                    value: value.clone(),
                    reason: e.to_string(),
                })
        };
        let effective_config = get("effective_config")?;
        validate_json(&effective_config)?;
        let format_version = number("format_version")?;
        let format_version =
            u32::try_from(format_version).map_err(|e| RecorderError::BadMetadata {
                key: "format_version",
                value: format_version.to_string(),
                reason: e.to_string(),
            })?;
        Ok(Self {
            server_version: get("server_version")?,
            git_commit: get("git_commit")?,
            effective_config,
            session_seed: number("session_seed")?,
            robot_model_digest: get("robot_model_digest")?,
            session_id: get("session_id")?,
            format_version,
        })
    }

    /// The effective configuration, parsed.
    pub fn effective_config_json(&self) -> Result<serde_json::Value, RecorderError> {
        serde_json::from_str(&self.effective_config).map_err(|e| RecorderError::BadMetadata {
            key: "effective_config",
            value: self.effective_config.clone(),
            reason: e.to_string(),
        })
    }
}

pub(crate) fn validate_json(config: &str) -> Result<(), RecorderError> {
    serde_json::from_str::<serde_json::Value>(config)
        .map(|_| ())
        .map_err(|e| RecorderError::BadMetadata {
            key: "effective_config",
            value: config.to_owned(),
            reason: e.to_string(),
        })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample() -> SessionMetadata {
        SessionMetadata {
            server_version: "0.1.0".into(),
            git_commit: "abc123".into(),
            effective_config: r#"{"limits":{"open_sessions":64}}"#.into(),
            session_seed: u64::MAX,
            robot_model_digest: "sha256:00ff".into(),
            session_id: "s-1".into(),
            format_version: FORMAT_VERSION,
        }
    }

    #[test]
    fn round_trips_through_the_map() {
        let meta = sample();
        let map = meta.to_map();
        assert_eq!(map["session_seed"], "18446744073709551615");
        assert_eq!(SessionMetadata::from_map(&map).unwrap(), meta);
        assert_eq!(
            meta.effective_config_json().unwrap()["limits"]["open_sessions"],
            64
        );
    }

    #[test]
    fn names_the_missing_or_bad_key() {
        let mut map = sample().to_map();
        map.remove("robot_model_digest");
        assert!(matches!(
            SessionMetadata::from_map(&map),
            Err(RecorderError::MissingMetadata {
                key: "robot_model_digest"
            })
        ));
        let mut map = sample().to_map();
        map.insert("session_seed".into(), "-1".into());
        assert!(matches!(
            SessionMetadata::from_map(&map),
            Err(RecorderError::BadMetadata {
                key: "session_seed",
                ..
            })
        ));
        let mut map = sample().to_map();
        map.insert("effective_config".into(), "{not json".into());
        assert!(matches!(
            SessionMetadata::from_map(&map),
            Err(RecorderError::BadMetadata {
                key: "effective_config",
                ..
            })
        ));
    }
}
