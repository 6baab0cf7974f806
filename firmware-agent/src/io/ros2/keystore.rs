//! An SROS2-style keystore made with OpenSSL (`instructnav keystore`, feature `security`): one
//! CA that is both the identity CA and the permissions CA (as `ros2 security create_keystore`
//! makes it), the signed domain governance, and per enclave a P-256 key, its certificate (subject
//! `CN=<enclave>`, signed by the CA) and its signed permissions.
//!
//! ```text
//! KEYSTORE/public/{ca,identity_ca,permissions_ca}.cert.pem
//! KEYSTORE/private/ca.key.pem                      (mode 0600)
//! KEYSTORE/enclaves/governance.{xml,p7s}
//! KEYSTORE/enclaves/<enclave>/{identity_ca.cert.pem, permissions_ca.cert.pem, cert.pem,
//!                              key.pem (0600), governance.p7s, permissions.{xml,p7s}}
//! ```
//!
//! Documents are signed as S/MIME with a detached signature and a `text/plain` part, as
//! `openssl smime -sign -text` (SROS2's signing) writes them.

use crate::io::ros::permissions::{governance_xml, utc_timestamp, Grant};
use crate::io::ros::security::enclave_dir;
use openssl::asn1::Asn1Time;
use openssl::bn::{BigNum, MsbOption};
use openssl::ec::{EcGroup, EcKey};
use openssl::hash::MessageDigest;
use openssl::nid::Nid;
use openssl::pkcs7::{Pkcs7, Pkcs7Flags};
use openssl::pkey::{PKey, Private};
use openssl::stack::Stack;
use openssl::x509::extension::{BasicConstraints, KeyUsage, SubjectKeyIdentifier};
use openssl::x509::{X509NameBuilder, X509};
use std::io::Write;
use std::path::{Path, PathBuf};

#[derive(Debug, thiserror::Error)]
pub enum KeystoreError {
    #[error("keystore {0}: already exists (remove it or choose another directory)")]
    Exists(String),
    #[error("keystore {root}: {missing} not found (make one with `instructnav keystore create`)")]
    NotAKeystore { root: String, missing: String },
    #[error("{path}: {source}")]
    Io {
        path: String,
        source: std::io::Error,
    },
    #[error("OpenSSL ({what}): {source}")]
    Ssl {
        what: &'static str,
        source: openssl::error::ErrorStack,
    },
    #[error(transparent)]
    Enclave(#[from] crate::io::ros::security::SecurityError),
}

fn ssl(what: &'static str) -> impl FnOnce(openssl::error::ErrorStack) -> KeystoreError {
    move |source| KeystoreError::Ssl { what, source }
}

fn io_err(path: &Path) -> impl FnOnce(std::io::Error) -> KeystoreError + '_ {
    move |source| KeystoreError::Io {
        path: path.display().to_string(),
        source,
    }
}

/// Writes `bytes` to `path`, readable by the owner only when `secret`.
fn write_file(path: &Path, bytes: &[u8], secret: bool) -> Result<(), KeystoreError> {
    use std::os::unix::fs::OpenOptionsExt;
    if let Some(dir) = path.parent() {
        std::fs::create_dir_all(dir).map_err(io_err(dir))?;
    }
    let mut o = std::fs::OpenOptions::new();
    o.write(true).create(true).truncate(true);
    o.mode(if secret { 0o600 } else { 0o644 });
    let mut f = o.open(path).map_err(io_err(path))?;
    f.write_all(bytes).map_err(io_err(path))
}

fn read_file(path: &Path) -> Result<Vec<u8>, KeystoreError> {
    std::fs::read(path).map_err(io_err(path))
}

fn new_key() -> Result<PKey<Private>, KeystoreError> {
    let group = EcGroup::from_curve_name(Nid::X9_62_PRIME256V1).map_err(ssl("P-256 group"))?;
    let key = EcKey::generate(&group).map_err(ssl("EC key"))?;
    PKey::from_ec_key(key).map_err(ssl("EC key"))
}

fn now_unix() -> i64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_secs() as i64)
        .unwrap_or(0)
}

/// Certificates and permissions start a day back, so a robot whose clock lags still accepts them.
const SKEW_S: i64 = 86_400;

/// A certificate for `cn`'s `key`, signed by `issuer` (`None`: self-signed, a CA).
fn certificate(
    cn: &str,
    key: &PKey<Private>,
    issuer: Option<(&X509, &PKey<Private>)>,
    days: u32,
) -> Result<X509, KeystoreError> {
    let mut name = X509NameBuilder::new().map_err(ssl("certificate"))?;
    name.append_entry_by_nid(Nid::COMMONNAME, cn)
        .map_err(ssl("certificate subject"))?;
    let name = name.build();
    let mut b = X509::builder().map_err(ssl("certificate"))?;
    let mut serial = BigNum::new().map_err(ssl("serial"))?;
    serial
        .rand(63, MsbOption::MAYBE_ZERO, false)
        .map_err(ssl("serial"))?;
    let now = now_unix();
    let not_before = Asn1Time::from_unix(now - SKEW_S).map_err(ssl("validity"))?;
    let not_after = Asn1Time::from_unix(now + i64::from(days) * 86_400).map_err(ssl("validity"))?;
    let serial = serial.to_asn1_integer().map_err(ssl("serial"))?;
    (|| -> Result<(), openssl::error::ErrorStack> {
        b.set_version(2)?;
        b.set_serial_number(&serial)?;
        b.set_subject_name(&name)?;
        b.set_issuer_name(issuer.map_or(&name, |(c, _)| c.subject_name()))?;
        b.set_pubkey(key)?;
        b.set_not_before(&not_before)?;
        b.set_not_after(&not_after)?;
        if issuer.is_none() {
            b.append_extension(BasicConstraints::new().critical().ca().build()?)?;
            b.append_extension(
                KeyUsage::new()
                    .critical()
                    .key_cert_sign()
                    .crl_sign()
                    .digital_signature()
                    .build()?,
            )?;
        } else {
            b.append_extension(BasicConstraints::new().critical().build()?)?;
            b.append_extension(
                KeyUsage::new()
                    .critical()
                    .digital_signature()
                    .key_agreement()
                    .build()?,
            )?;
        }
        let ski = SubjectKeyIdentifier::new().build(&b.x509v3_context(None, None))?;
        b.append_extension(ski)?;
        b.sign(issuer.map_or(key, |(_, k)| k), MessageDigest::sha256())
    })()
    .map_err(ssl("certificate"))?;
    Ok(b.build())
}

/// `doc` signed by `cert` / `key`: S/MIME, detached signature, text part.
fn sign_smime(doc: &[u8], cert: &X509, key: &PKey<Private>) -> Result<Vec<u8>, KeystoreError> {
    let flags = Pkcs7Flags::TEXT | Pkcs7Flags::DETACHED;
    let certs = Stack::new().map_err(ssl("signing"))?;
    let p7 = Pkcs7::sign(cert, key, &certs, doc, flags).map_err(ssl("signing"))?;
    p7.to_smime(doc, flags).map_err(ssl("S/MIME"))
}

/// A keystore on disk.
pub struct Keystore {
    root: PathBuf,
    ca: X509,
    ca_key: PKey<Private>,
}

impl Keystore {
    /// Makes a keystore at `root` (which must not hold one): a new CA valid for `days`, and the
    /// signed governance.
    pub fn create(root: &Path, days: u32) -> Result<Keystore, KeystoreError> {
        if root.join("public/ca.cert.pem").exists() || root.join("enclaves").exists() {
            return Err(KeystoreError::Exists(root.display().to_string()));
        }
        let ca_key = new_key()?;
        let ca = certificate("instructnav keystore CA", &ca_key, None, days)?;
        let pem = ca.to_pem().map_err(ssl("CA certificate"))?;
        for f in ["ca", "identity_ca", "permissions_ca"] {
            write_file(&root.join(format!("public/{f}.cert.pem")), &pem, false)?;
        }
        let key_pem = ca_key.private_key_to_pem_pkcs8().map_err(ssl("CA key"))?;
        write_file(&root.join("private/ca.key.pem"), &key_pem, true)?;
        let ks = Keystore {
            root: root.to_path_buf(),
            ca,
            ca_key,
        };
        ks.write_governance()?;
        Ok(ks)
    }

    /// (Re)writes the keystore's signed governance ([`governance_xml`]) and copies it into every
    /// enclave under `enclaves/` (a keystore from `ros2 security create_keystore` included).
    /// Returns the enclave directories updated.
    pub fn write_governance(&self) -> Result<Vec<PathBuf>, KeystoreError> {
        let gov = governance_xml();
        let enclaves = self.root.join("enclaves");
        write_file(&enclaves.join("governance.xml"), gov.as_bytes(), false)?;
        let signed = sign_smime(gov.as_bytes(), &self.ca, &self.ca_key)?;
        write_file(&enclaves.join("governance.p7s"), &signed, false)?;
        let mut updated = Vec::new();
        let mut todo = vec![enclaves];
        while let Some(dir) = todo.pop() {
            for entry in std::fs::read_dir(&dir).map_err(io_err(&dir))? {
                let path = entry.map_err(io_err(&dir))?.path();
                if !path.is_dir() {
                    continue;
                }
                if path.join("permissions.p7s").is_file() {
                    write_file(&path.join("governance.p7s"), &signed, false)?;
                    updated.push(path.clone());
                }
                // Enclaves nest (`/robot/camera` lives in `enclaves/robot/camera`).
                todo.push(path);
            }
        }
        updated.sort();
        Ok(updated)
    }

    /// Opens the keystore at `root` (its CA's certificate and key).
    pub fn open(root: &Path) -> Result<Keystore, KeystoreError> {
        let need = |rel: &str| {
            let p = root.join(rel);
            if p.is_file() {
                Ok(p)
            } else {
                Err(KeystoreError::NotAKeystore {
                    root: root.display().to_string(),
                    missing: rel.to_string(),
                })
            }
        };
        let ca = X509::from_pem(&read_file(&need("public/ca.cert.pem")?)?)
            .map_err(ssl("CA certificate"))?;
        let ca_key = PKey::private_key_from_pem(&read_file(&need("private/ca.key.pem")?)?)
            .map_err(ssl("CA key"))?;
        need("enclaves/governance.p7s")?;
        Ok(Keystore {
            root: root.to_path_buf(),
            ca,
            ca_key,
        })
    }

    pub fn root(&self) -> &Path {
        &self.root
    }

    /// Makes (or replaces) the enclave `grant.enclave`: a new key, its certificate and its
    /// permissions, valid for `days`. Returns the enclave's directory.
    pub fn create_enclave(&self, grant: &Grant, days: u32) -> Result<PathBuf, KeystoreError> {
        let dir = enclave_dir(&self.root, &grant.enclave)?;
        let key = new_key()?;
        let cert = certificate(&grant.enclave, &key, Some((&self.ca, &self.ca_key)), days)?;
        let ca_pem = self.ca.to_pem().map_err(ssl("CA certificate"))?;
        write_file(&dir.join("identity_ca.cert.pem"), &ca_pem, false)?;
        write_file(&dir.join("permissions_ca.cert.pem"), &ca_pem, false)?;
        let gov = read_file(&self.root.join("enclaves/governance.p7s"))?;
        write_file(&dir.join("governance.p7s"), &gov, false)?;
        let key_pem = key.private_key_to_pem_pkcs8().map_err(ssl("enclave key"))?;
        write_file(&dir.join("key.pem"), &key_pem, true)?;
        let cert_pem = cert.to_pem().map_err(ssl("enclave certificate"))?;
        write_file(&dir.join("cert.pem"), &cert_pem, false)?;
        let now = now_unix();
        let xml = grant.permissions_xml(
            &utc_timestamp(now - SKEW_S),
            &utc_timestamp(now + i64::from(days) * 86_400),
        );
        write_file(&dir.join("permissions.xml"), xml.as_bytes(), false)?;
        let signed = sign_smime(xml.as_bytes(), &self.ca, &self.ca_key)?;
        write_file(&dir.join("permissions.p7s"), &signed, false)?;
        Ok(dir)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::io::ros::config::RosConfig;
    use crate::io::ros::permissions::Role;
    use crate::io::ros::security::{SecurityConfig, ENCLAVE_FILES};
    use std::process::Command;

    fn openssl(args: &[&str]) -> std::process::Output {
        Command::new("openssl")
            .args(args)
            .output()
            .expect("the openssl command line (Debian's openssl package)")
    }

    /// What we write is what OpenSSL's own tools (SROS2 signs and checks with them) accept:
    /// the enclave certificate chains to the CA, both documents verify against it, and the
    /// enclave resolves with every file RustDDS reads.
    #[test]
    fn the_keystore_verifies_with_the_openssl_tools() {
        let tmp = tempfile::tempdir().unwrap();
        let root = tmp.path().join("ks");
        let ks = Keystore::create(&root, 30).unwrap();
        assert!(matches!(
            Keystore::create(&root, 30),
            Err(KeystoreError::Exists(_))
        ));
        let ros = RosConfig::default();
        let dir = ks
            .create_enclave(
                &Grant::for_role(Role::Node, "/robot1/instructnav", &ros),
                30,
            )
            .unwrap();
        let p = |f: &str| dir.join(f).to_str().unwrap().to_string();
        let v = openssl(&[
            "verify",
            "-CAfile",
            &p("identity_ca.cert.pem"),
            &p("cert.pem"),
        ]);
        assert!(v.status.success(), "{}", String::from_utf8_lossy(&v.stderr));
        let subject = openssl(&["x509", "-noout", "-subject", "-in", &p("cert.pem")]);
        assert!(String::from_utf8_lossy(&subject.stdout).contains("CN = /robot1/instructnav"));
        for doc in ["permissions.p7s", "governance.p7s"] {
            let v = openssl(&[
                "smime",
                "-verify",
                "-in",
                &p(doc),
                "-CAfile",
                &p("permissions_ca.cert.pem"),
            ]);
            assert!(
                v.status.success(),
                "{doc}: {}",
                String::from_utf8_lossy(&v.stderr)
            );
            assert!(String::from_utf8_lossy(&v.stdout).contains("<dds"), "{doc}");
        }
        use std::os::unix::fs::PermissionsExt;
        let mode = std::fs::metadata(dir.join("key.pem"))
            .unwrap()
            .permissions()
            .mode();
        assert_eq!(mode & 0o077, 0, "key.pem is readable by others: {mode:o}");
        let cfg = SecurityConfig {
            enable: true,
            keystore: root.to_str().unwrap().into(),
            enclave: "/robot1/instructnav".into(),
            ..Default::default()
        };
        let e = cfg.resolve_with(|_| None).unwrap().unwrap();
        assert_eq!(e.dir, dir);
        assert!(ENCLAVE_FILES.iter().all(|f| dir.join(f).is_file()));
        // Reopened, it signs enclaves with the same CA.
        let again = Keystore::open(&root).unwrap();
        let d2 = again
            .create_enclave(&Grant::for_role(Role::Robot, "/robot", &ros), 30)
            .unwrap();
        let v = openssl(&[
            "verify",
            "-CAfile",
            root.join("public/ca.cert.pem").to_str().unwrap(),
            d2.join("cert.pem").to_str().unwrap(),
        ]);
        assert!(v.status.success());
        let not = Keystore::open(tmp.path()).err().unwrap().to_string();
        assert!(not.contains("public/ca.cert.pem"), "{not}");
    }

    /// A keystore whose enclaves carry SROS2's default governance (payload protection on) is
    /// re-signed in place, nested enclaves included, and the result verifies.
    #[test]
    fn re_signing_the_governance_reaches_every_enclave() {
        let tmp = tempfile::tempdir().unwrap();
        let root = tmp.path().join("ks");
        let ks = Keystore::create(&root, 30).unwrap();
        let ros = RosConfig::default();
        let a = ks
            .create_enclave(&Grant::for_role(Role::Node, "/instructnav", &ros), 30)
            .unwrap();
        let b = ks
            .create_enclave(&Grant::for_role(Role::Robot, "/robot/base", &ros), 30)
            .unwrap();
        let sros2 = governance_xml().replace(
            "<data_protection_kind>NONE<",
            "<data_protection_kind>ENCRYPT<",
        );
        let bad = sign_smime(sros2.as_bytes(), &ks.ca, &ks.ca_key).unwrap();
        for d in [&a, &b] {
            std::fs::write(d.join("governance.p7s"), &bad).unwrap();
            let g = std::fs::read(d.join("governance.p7s")).unwrap();
            assert!(crate::io::ros::security::governance_problem(&g).is_some());
        }
        let updated = Keystore::open(&root).unwrap().write_governance().unwrap();
        assert_eq!(updated, vec![a.clone(), b.clone()]);
        for d in [&a, &b] {
            let g = std::fs::read(d.join("governance.p7s")).unwrap();
            assert_eq!(crate::io::ros::security::governance_problem(&g), None);
            let v = openssl(&[
                "smime",
                "-verify",
                "-in",
                d.join("governance.p7s").to_str().unwrap(),
                "-CAfile",
                d.join("permissions_ca.cert.pem").to_str().unwrap(),
            ]);
            assert!(v.status.success(), "{}", String::from_utf8_lossy(&v.stderr));
        }
    }
}
