//! The robot login. From a robot URL's user info (`kortex://USER:PASSWORD@HOST[:PORT]`,
//! percent-encoded), else from `HOLOPLAN_KORTEX_USER` / `HOLOPLAN_KORTEX_PASSWORD`, else
//! Kinova's factory default `admin`/`admin`. Never printed: `Debug` redacts the password.

use crate::error::DriverError;

/// The environment variable naming the robot user.
pub const KORTEX_USER_ENV: &str = "HOLOPLAN_KORTEX_USER";
/// The environment variable holding the robot password.
pub const KORTEX_PASSWORD_ENV: &str = "HOLOPLAN_KORTEX_PASSWORD";

/// What `Debug` shows in place of a secret.
pub(crate) const REDACTED: &str = "<redacted>";

/// A Kortex session login.
#[derive(Clone, PartialEq, Eq)]
pub struct KortexCredentials {
    /// User name.
    pub username: String,
    /// Password.
    pub password: String,
}

impl Default for KortexCredentials {
    /// Kinova's factory login, `admin`/`admin`.
    fn default() -> Self {
        Self {
            username: "admin".to_owned(),
            password: "admin".to_owned(),
        }
    }
}

impl std::fmt::Debug for KortexCredentials {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("KortexCredentials")
            .field("username", &self.username)
            .field("password", &REDACTED)
            .finish()
    }
}

impl KortexCredentials {
    /// The login for a robot URL whose user info (the part before `@`, if any) is
    /// `userinfo`: `USER:PASSWORD` percent-decoded; without one, `env` (a variable lookup,
    /// `std::env::var` in the binary) gives [`KORTEX_USER_ENV`] and [`KORTEX_PASSWORD_ENV`],
    /// each defaulting to `admin`. Errors never echo the password.
    pub fn resolve(
        userinfo: Option<&str>,
        env: impl Fn(&str) -> Option<String>,
    ) -> Result<Self, DriverError> {
        let bad = |reason: &str| DriverError::InvalidConfig {
            field: "robot",
            reason: reason.to_owned(),
        };
        let Some(userinfo) = userinfo else {
            let default = Self::default();
            return Ok(Self {
                username: env(KORTEX_USER_ENV).unwrap_or(default.username),
                password: env(KORTEX_PASSWORD_ENV).unwrap_or(default.password),
            });
        };
        let Some((user, password)) = userinfo.split_once(':') else {
            return Err(bad("user info must be USER:PASSWORD"));
        };
        let username =
            percent_decode(user).ok_or_else(|| bad("user is not valid percent-encoding"))?;
        let password = percent_decode(password)
            .ok_or_else(|| bad("password is not valid percent-encoding"))?;
        if username.is_empty() {
            return Err(bad("user is empty"));
        }
        Ok(Self { username, password })
    }
}

/// `%XX`-decodes `text` (UTF-8 result); `None` on a malformed escape or invalid UTF-8.
fn percent_decode(text: &str) -> Option<String> {
    let bytes = text.as_bytes();
    let mut out = Vec::with_capacity(bytes.len());
    let mut i = 0;
    while let Some(&byte) = bytes.get(i) {
        if byte == b'%' {
            let hex = std::str::from_utf8(bytes.get(i + 1..i + 3)?).ok()?;
            out.push(u8::from_str_radix(hex, 16).ok()?);
            i += 3;
        } else {
            out.push(byte);
            i += 1;
        }
    }
    String::from_utf8(out).ok()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn no_env(_: &str) -> Option<String> {
        None
    }

    #[test]
    fn url_user_info_wins_and_is_percent_decoded() {
        let env = |name: &str| Some(format!("from-{name}"));
        let got = KortexCredentials::resolve(Some("ops:s%40cret%3Ax"), env).unwrap();
        assert_eq!(got.username, "ops");
        assert_eq!(got.password, "s@cret:x");
    }

    #[test]
    fn environment_then_factory_default() {
        let env = |name: &str| (name == KORTEX_PASSWORD_ENV).then(|| "hunter2".to_owned());
        let got = KortexCredentials::resolve(None, env).unwrap();
        assert_eq!(
            (got.username.as_str(), got.password.as_str()),
            ("admin", "hunter2")
        );
        assert_eq!(
            KortexCredentials::resolve(None, no_env).unwrap(),
            KortexCredentials::default()
        );
    }

    #[test]
    fn malformed_user_info_is_refused_without_echoing_it() {
        for userinfo in ["justuser", ":pw", "u:bad%zz", "u:%4"] {
            let error = KortexCredentials::resolve(Some(userinfo), no_env).unwrap_err();
            let text = error.to_string();
            assert!(!text.contains("bad%zz") && !text.contains("pw"), "{text}");
        }
    }

    #[test]
    fn debug_redacts_the_password() {
        let credentials = KortexCredentials {
            username: "ops".to_owned(),
            password: "hunter2".to_owned(),
        };
        let text = format!("{credentials:?}");
        assert!(text.contains("ops") && !text.contains("hunter2"), "{text}");
        let config = crate::KortexConfig::default().with_credentials(credentials);
        let text = format!("{config:?}");
        assert!(!text.contains("hunter2"), "{text}");
        assert_eq!(config.credentials().password, "hunter2");
    }
}
