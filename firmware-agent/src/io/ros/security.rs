//! DDS Security settings (`[ros.security]` in the robot file) and the SROS2 keystore layout.
//!
//! A keystore (SROS2's `ros2 security create_keystore`, or `instructnav keystore create`) holds one
//! directory per enclave under `KEYSTORE/enclaves/`, named by the enclave's path (`/instructnav` →
//! `KEYSTORE/enclaves/instructnav/`), with the six files of [`ENCLAVE_FILES`]. The environment
//! overrides the file as it does for rcl:
//!
//! | variable                        | key        | values                              |
//! |---------------------------------|------------|-------------------------------------|
//! | `ROS_SECURITY_ENABLE`           | `enable`   | `true` / `false`                    |
//! | `ROS_SECURITY_KEYSTORE`         | `keystore` | the keystore's root directory       |
//! | `ROS_SECURITY_ENCLAVE_OVERRIDE` | `enclave`  | an absolute enclave path            |
//! | `ROS_SECURITY_STRATEGY`         | `strategy` | `Enforce` / `Permissive`            |
//!
//! `Enforce` refuses to start without the enclave's files; `Permissive` (SROS2's default when the
//! variable is unset is also permissive, ours is `Enforce`: a robot that was meant to be secured
//! must not quietly run open) warns and runs unsecured.

use serde::Deserialize;
use std::path::{Path, PathBuf};

/// The files an enclave directory holds (SROS2's names, which RustDDS reads).
pub const ENCLAVE_FILES: [&str; 6] = [
    "identity_ca.cert.pem",
    "cert.pem",
    "key.pem",
    "permissions_ca.cert.pem",
    "governance.p7s",
    "permissions.p7s",
];

/// What to do when security is enabled but the enclave's files are missing.
#[derive(Debug, Clone, Copy, Deserialize, PartialEq, Eq, Default)]
#[serde(rename_all = "snake_case")]
pub enum Strategy {
    /// Refuse to start.
    #[default]
    Enforce,
    /// Warn and run without security.
    Permissive,
}

/// `[ros.security]`: DDS Security (authentication, access control, encryption) for every
/// participant this process creates. Needs a build with the `security` feature.
#[derive(Debug, Clone, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct SecurityConfig {
    pub enable: bool,
    /// The keystore's root directory (relative paths: to the working directory, as for rcl).
    pub keystore: String,
    /// This process's enclave, an absolute path under `keystore/enclaves`.
    pub enclave: String,
    pub strategy: Strategy,
}

impl Default for SecurityConfig {
    fn default() -> Self {
        SecurityConfig {
            enable: false,
            keystore: String::new(),
            enclave: "/instructnav".into(),
            strategy: Strategy::Enforce,
        }
    }
}

#[derive(Debug, thiserror::Error, PartialEq)]
pub enum SecurityError {
    #[error("DDS Security: {var}={value:?}: expected {expected}")]
    BadEnv {
        var: &'static str,
        value: String,
        expected: &'static str,
    },
    #[error("DDS Security is enabled but no keystore is set (`ros.security.keystore` or ROS_SECURITY_KEYSTORE)")]
    NoKeystore,
    #[error(
        "DDS Security: enclave {enclave:?}: {why} (an absolute path such as \"/instructnav\")"
    )]
    BadEnclave { enclave: String, why: &'static str },
    #[error("DDS Security: enclave {enclave} in keystore {keystore}: {dir} lacks {missing} (make them with `instructnav keystore enclave` or `ros2 security create_enclave`)")]
    Missing {
        enclave: String,
        keystore: String,
        dir: String,
        missing: String,
    },
    #[error("DDS Security is enabled (enclave {enclave}) but this build has no security support: build with `--features security`")]
    NotBuilt { enclave: String },
}

/// The enclave a participant is secured with.
#[derive(Debug, Clone, PartialEq)]
pub struct Enclave {
    /// Its path, e.g. `/instructnav`.
    pub name: String,
    /// `KEYSTORE/enclaves/<name>`, holding [`ENCLAVE_FILES`].
    pub dir: PathBuf,
}

/// The directory of enclave `name` in `keystore`.
pub fn enclave_dir(keystore: &Path, name: &str) -> Result<PathBuf, SecurityError> {
    let bad = |why| SecurityError::BadEnclave {
        enclave: name.to_string(),
        why,
    };
    let rel = name.strip_prefix('/').ok_or_else(|| bad("not absolute"))?;
    let mut dir = keystore.join("enclaves");
    for part in rel.split('/').filter(|p| !p.is_empty()) {
        if part == "." || part == ".." {
            return Err(bad("`.` and `..` are not allowed"));
        }
        dir.push(part);
    }
    Ok(dir)
}

impl SecurityConfig {
    /// The enclave to secure participants with, `None` when security is off (or missing under
    /// [`Strategy::Permissive`], with a warning). Reads the environment (see the module doc).
    pub fn resolve(&self) -> Result<Option<Enclave>, SecurityError> {
        self.resolve_with(|k| std::env::var(k).ok().filter(|v| !v.is_empty()))
    }

    /// [`Self::resolve`] with `env` standing for the environment.
    pub fn resolve_with(
        &self,
        env: impl Fn(&str) -> Option<String>,
    ) -> Result<Option<Enclave>, SecurityError> {
        let enable = match env("ROS_SECURITY_ENABLE") {
            None => self.enable,
            Some(v) => match v.as_str() {
                "true" => true,
                "false" => false,
                _ => {
                    return Err(SecurityError::BadEnv {
                        var: "ROS_SECURITY_ENABLE",
                        value: v,
                        expected: "`true` or `false`",
                    })
                }
            },
        };
        if !enable {
            return Ok(None);
        }
        let strategy = match env("ROS_SECURITY_STRATEGY") {
            None => self.strategy,
            Some(v) => match v.to_ascii_lowercase().as_str() {
                "enforce" => Strategy::Enforce,
                "permissive" => Strategy::Permissive,
                _ => {
                    return Err(SecurityError::BadEnv {
                        var: "ROS_SECURITY_STRATEGY",
                        value: v,
                        expected: "`Enforce` or `Permissive`",
                    })
                }
            },
        };
        let keystore = env("ROS_SECURITY_KEYSTORE").unwrap_or_else(|| self.keystore.clone());
        let name = env("ROS_SECURITY_ENCLAVE_OVERRIDE").unwrap_or_else(|| self.enclave.clone());
        let missing = |missing: String, dir: &Path| SecurityError::Missing {
            enclave: name.clone(),
            keystore: keystore.clone(),
            dir: dir.display().to_string(),
            missing,
        };
        let problem = if keystore.is_empty() {
            SecurityError::NoKeystore
        } else {
            let dir = enclave_dir(Path::new(&keystore), &name)?;
            let absent: Vec<&str> = ENCLAVE_FILES
                .iter()
                .copied()
                .filter(|f| !dir.join(f).is_file())
                .collect();
            if absent.is_empty() {
                return Ok(Some(Enclave { name, dir }));
            }
            missing(absent.join(", "), &dir)
        };
        match strategy {
            Strategy::Enforce => Err(problem),
            Strategy::Permissive => {
                tracing::warn!(
                    "{problem}; the strategy is Permissive: running WITHOUT DDS Security"
                );
                Ok(None)
            }
        }
    }
}

impl crate::params::Params for SecurityConfig {
    fn validate(&self) -> Result<(), crate::params::ParamError> {
        if self.enable && !self.enclave.starts_with('/') {
            return Err(crate::params::ParamError {
                key: "enclave".into(),
                value: format!("{:?}", self.enclave),
                expected: "an absolute enclave path such as \"/instructnav\"".into(),
            });
        }
        Ok(())
    }
}

/// Why the signed governance `governance` (an S/MIME `governance.p7s`, its XML in clear text)
/// will not work with this DDS stack, if it will not: a `data_protection_kind` of ENCRYPT or SIGN
/// (SROS2's default), which RustDDS 0.15.1 mis-keys on resent samples (see
/// [`super::permissions::governance_xml`]). `instructnav keystore governance` re-signs a keystore
/// with one that works.
pub fn governance_problem(governance: &[u8]) -> Option<String> {
    let text: String = String::from_utf8_lossy(governance)
        .chars()
        .filter(|c| !c.is_whitespace())
        .collect();
    [
        "ENCRYPT",
        "SIGN",
        "ENCRYPT_WITH_ORIGIN_AUTHENTICATION",
        "SIGN_WITH_ORIGIN_AUTHENTICATION",
    ]
    .iter()
    .find(|k| text.contains(&format!("<data_protection_kind>{k}</data_protection_kind>")))
    .map(|k| {
        format!(
            "its governance sets data_protection_kind {k}: RustDDS then fails to decrypt \
                 resent samples, so latched topics such as the instruction never arrive; re-sign \
                 it with `instructnav keystore governance KEYSTORE` (submessages stay encrypted)"
        )
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::collections::HashMap;

    fn env<'a>(vars: &'a [(&'a str, &'a str)]) -> impl Fn(&str) -> Option<String> + 'a {
        let m: HashMap<&str, &str> = vars.iter().copied().collect();
        move |k| m.get(k).map(|v| v.to_string())
    }

    fn keystore_with(files: &[&str]) -> tempfile::TempDir {
        let ks = tempfile::tempdir().unwrap();
        let dir = ks.path().join("enclaves/robot1/instructnav");
        std::fs::create_dir_all(&dir).unwrap();
        for f in files {
            std::fs::write(dir.join(f), "x").unwrap();
        }
        ks
    }

    #[test]
    fn off_unless_enabled_and_the_environment_overrides_the_file() {
        let c = SecurityConfig::default();
        assert_eq!(c.resolve_with(env(&[])), Ok(None));
        let ks = keystore_with(&ENCLAVE_FILES);
        let path = ks.path().to_str().unwrap();
        let on = [
            ("ROS_SECURITY_ENABLE", "true"),
            ("ROS_SECURITY_KEYSTORE", path),
            ("ROS_SECURITY_ENCLAVE_OVERRIDE", "/robot1/instructnav"),
        ];
        let e = c.resolve_with(env(&on)).unwrap().unwrap();
        assert_eq!(e.name, "/robot1/instructnav");
        assert_eq!(e.dir, ks.path().join("enclaves/robot1/instructnav"));
        // The file enables it; the environment may turn it off.
        let file = SecurityConfig {
            enable: true,
            keystore: path.into(),
            enclave: "/robot1/instructnav".into(),
            ..Default::default()
        };
        assert!(file.resolve_with(env(&[])).unwrap().is_some());
        assert_eq!(
            file.resolve_with(env(&[("ROS_SECURITY_ENABLE", "false")])),
            Ok(None)
        );
        let bad = file.resolve_with(env(&[("ROS_SECURITY_ENABLE", "yes")]));
        assert!(
            matches!(
                bad,
                Err(SecurityError::BadEnv {
                    var: "ROS_SECURITY_ENABLE",
                    ..
                })
            ),
            "{bad:?}"
        );
    }

    #[test]
    fn missing_files_are_named_and_refused_unless_permissive() {
        let ks = keystore_with(&["cert.pem", "key.pem"]);
        let c = SecurityConfig {
            enable: true,
            keystore: ks.path().to_str().unwrap().into(),
            enclave: "/robot1/instructnav".into(),
            ..Default::default()
        };
        let msg = c.resolve_with(env(&[])).unwrap_err().to_string();
        for f in [
            "identity_ca.cert.pem",
            "permissions_ca.cert.pem",
            "governance.p7s",
            "permissions.p7s",
            "/robot1/instructnav",
        ] {
            assert!(msg.contains(f), "{msg}");
        }
        assert!(!msg.contains("key.pem,"), "{msg}");
        let permissive = env(&[("ROS_SECURITY_STRATEGY", "Permissive")]);
        assert_eq!(c.resolve_with(permissive), Ok(None));
        let no_keystore = SecurityConfig {
            keystore: String::new(),
            ..c.clone()
        };
        assert_eq!(
            no_keystore.resolve_with(env(&[])),
            Err(SecurityError::NoKeystore)
        );
    }

    #[test]
    fn enclave_paths_stay_inside_the_keystore() {
        let ks = Path::new("/ks");
        assert_eq!(
            enclave_dir(ks, "/a/b").unwrap(),
            PathBuf::from("/ks/enclaves/a/b")
        );
        assert!(enclave_dir(ks, "a").is_err());
        assert!(enclave_dir(ks, "/a/../../etc").is_err());
    }

    #[test]
    fn a_governance_that_protects_payloads_is_named_as_the_problem() {
        let sros2 = b"Content-Type: text/plain\r\n\r\n<topic_rule>\r\n  <metadata_protection_kind>ENCRYPT</metadata_protection_kind>\r\n  <data_protection_kind>\r\n ENCRYPT </data_protection_kind>";
        let why = governance_problem(sros2).expect("SROS2's default governance");
        assert!(why.contains("data_protection_kind ENCRYPT"), "{why}");
        let ours = crate::io::ros::permissions::governance_xml();
        assert_eq!(governance_problem(ours.as_bytes()), None);
    }
}
