//! SROS2 keystores: making them (the layout `ros2 security create_keystore` and
//! `create_enclave` write, so either tool's files work with the other's), finding a process's
//! enclave as rcl does (flags, then `ROS_SECURITY_*`), and checking it before DDS sees it, so a
//! station with an unreadable or expired identity refuses to start and says why.
//!
//! DDS Security itself (PKI-DH, signed governance and permissions, AES-GCM) is RustDDS's
//! builtin plugins; this module only owns the files they read.

use openssl::asn1::Asn1Time;
use openssl::bn::{BigNum, MsbOption};
use openssl::ec::{EcGroup, EcKey};
use openssl::hash::MessageDigest;
use openssl::nid::Nid;
use openssl::pkcs7::{Pkcs7, Pkcs7Flags};
use openssl::pkey::{PKey, Private};
use openssl::stack::Stack;
use openssl::x509::extension::BasicConstraints;
use openssl::x509::store::X509StoreBuilder;
use openssl::x509::{X509Name, X509NameBuilder, X509};
use std::path::{Path, PathBuf};

/// The enclave `run` and `demo` use unless told otherwise.
pub const STATION_ENCLAVE: &str = "/airswarm/station";
/// The enclave `worker` uses unless told otherwise.
pub const WORKER_ENCLAVE: &str = "/airswarm/worker";
/// The enclave `slam --ros` uses unless told otherwise.
pub const MAPPER_ENCLAVE: &str = "/airswarm/mapper";

/// The CA's common name, as sros2 names it.
const CA_NAME: &str = "sros2CA";
/// How long certificates and permissions are valid, as sros2 makes them.
const VALID_DAYS: u32 = 3650;

/// Why a keystore could not be made, or an enclave cannot be used.
#[derive(Debug, thiserror::Error)]
pub enum SecurityError {
    /// Reading or writing a keystore file failed.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// Why.
        source: std::io::Error,
    },
    /// OpenSSL refused (a key, a certificate, a signature).
    #[error("{what}: {source}")]
    Crypto {
        /// What was being done.
        what: String,
        /// OpenSSL's errors.
        source: openssl::error::ErrorStack,
    },
    /// The directory is not a keystore (`create` makes one).
    #[error("{0} is not an SROS2 keystore (no public/identity_ca.cert.pem, public/permissions_ca.cert.pem, private/identity_ca.key.pem, private/permissions_ca.key.pem, enclaves/governance.p7s); make one with `airswarm ros keystore create {0}` or `ros2 security create_keystore {0}`")]
    NotKeystore(PathBuf),
    /// An enclave name must be a ROS 2 namespace (`/airswarm/station`).
    #[error("enclave name {0:?} is not an absolute ROS 2 namespace (like /airswarm/station)")]
    EnclaveName(String),
    /// The keystore has no such enclave.
    #[error("keystore {keystore} has no enclave {enclave} ({dir} is missing); make it with `airswarm ros keystore enclave {keystore} {enclave}` (enclaves there: {present})")]
    NoEnclave {
        /// The keystore.
        keystore: PathBuf,
        /// The enclave asked for.
        enclave: String,
        /// Its directory.
        dir: PathBuf,
        /// The enclaves the keystore has.
        present: String,
    },
    /// A certificate is outside its validity period.
    #[error("{path}: certificate {subject} is not valid now (valid {not_before} to {not_after}); make a new enclave")]
    Expired {
        /// The certificate's file.
        path: PathBuf,
        /// Its subject.
        subject: String,
        /// Valid from.
        not_before: String,
        /// Valid until.
        not_after: String,
    },
    /// A file is not what an enclave needs (a certificate not from the CA, a bad signature).
    #[error("{path}: {why}")]
    Invalid {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        why: String,
    },
    /// `ROS_SECURITY_ENABLE=true` with `ROS_SECURITY_STRATEGY=Enforce` and no keystore.
    #[error("ROS_SECURITY_ENABLE=true and ROS_SECURITY_STRATEGY=Enforce, but {0}")]
    Enforced(String),
}

/// What an enclave may do on the domain.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Role {
    /// Everything, as sros2's default policy allows: every topic, service and action.
    Operator,
    /// Read every topic; publish only ROS 2's own graph topics; call no service: it cannot
    /// move a drone.
    Observer,
}

impl std::str::FromStr for Role {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "operator" => Ok(Role::Operator),
            "observer" => Ok(Role::Observer),
            other => Err(format!("unknown role {other:?}: operator or observer")),
        }
    }
}

fn io(path: &Path) -> impl FnOnce(std::io::Error) -> SecurityError + '_ {
    move |source| SecurityError::Io {
        path: path.to_path_buf(),
        source,
    }
}

fn crypto(what: impl Into<String>) -> impl FnOnce(openssl::error::ErrorStack) -> SecurityError {
    let what = what.into();
    move |source| SecurityError::Crypto { what, source }
}

fn write(path: &Path, bytes: &[u8]) -> Result<(), SecurityError> {
    std::fs::write(path, bytes).map_err(io(path))
}

fn read(path: &Path) -> Result<Vec<u8>, SecurityError> {
    std::fs::read(path).map_err(io(path))
}

fn mkdir(path: &Path) -> Result<(), SecurityError> {
    std::fs::create_dir_all(path).map_err(io(path))
}

/// `dst` -> `src` (relative), replacing what is there, as sros2 links the shared files.
fn link(src: &Path, dst: &Path) -> Result<(), SecurityError> {
    if dst.symlink_metadata().is_ok() {
        std::fs::remove_file(dst).map_err(io(dst))?;
    }
    std::os::unix::fs::symlink(src, dst).map_err(io(dst))
}

fn name(common_name: &str) -> Result<X509Name, SecurityError> {
    let mut b = X509NameBuilder::new().map_err(crypto("name"))?;
    b.append_entry_by_nid(Nid::COMMONNAME, common_name)
        .map_err(crypto(format!("name CN={common_name}")))?;
    Ok(b.build())
}

/// A fresh prime256v1 key (DDS Security 9.3.1) and its certificate for `subject`, signed by
/// `issuer` (self-signed when `None`), valid from now for `VALID_DAYS`.
fn key_and_cert(
    subject: &str,
    issuer: Option<(&X509, &PKey<Private>)>,
) -> Result<(PKey<Private>, X509), SecurityError> {
    let what = format!("certificate for {subject}");
    let group = EcGroup::from_curve_name(Nid::X9_62_PRIME256V1).map_err(crypto(&what))?;
    let key = PKey::from_ec_key(EcKey::generate(&group).map_err(crypto(&what))?)
        .map_err(crypto(&what))?;
    let mut b = X509::builder().map_err(crypto(&what))?;
    b.set_version(2).map_err(crypto(&what))?;
    let mut serial = BigNum::new().map_err(crypto(&what))?;
    serial
        .rand(159, MsbOption::MAYBE_ZERO, false)
        .map_err(crypto(&what))?;
    let serial = serial.to_asn1_integer().map_err(crypto(&what))?;
    b.set_serial_number(&serial).map_err(crypto(&what))?;
    let subject_name = name(subject)?;
    b.set_subject_name(&subject_name).map_err(crypto(&what))?;
    match issuer {
        Some((cert, _)) => b.set_issuer_name(cert.subject_name()),
        None => b.set_issuer_name(&subject_name),
    }
    .map_err(crypto(&what))?;
    b.set_pubkey(&key).map_err(crypto(&what))?;
    let from = Asn1Time::days_from_now(0).map_err(crypto(&what))?;
    b.set_not_before(&from).map_err(crypto(&what))?;
    let until = Asn1Time::days_from_now(VALID_DAYS).map_err(crypto(&what))?;
    b.set_not_after(&until).map_err(crypto(&what))?;
    let constraints = match issuer {
        None => BasicConstraints::new().critical().ca().pathlen(1).build(),
        Some(_) => BasicConstraints::new().build(),
    }
    .map_err(crypto(&what))?;
    b.append_extension(constraints).map_err(crypto(&what))?;
    let signer = issuer.map_or(&key, |(_, k)| k);
    b.sign(signer, MessageDigest::sha256())
        .map_err(crypto(&what))?;
    Ok((key, b.build()))
}

fn write_key_cert(
    key: &PKey<Private>,
    cert: &X509,
    key_path: &Path,
    cert_path: &Path,
) -> Result<(), SecurityError> {
    let pem = key
        .private_key_to_pem_pkcs8()
        .map_err(crypto("writing the key"))?;
    write(key_path, &pem)?;
    // A private key is for its owner's eyes only (sros2 leaves it to the umask).
    use std::os::unix::fs::PermissionsExt;
    std::fs::set_permissions(key_path, std::fs::Permissions::from_mode(0o600))
        .map_err(io(key_path))?;
    let pem = cert.to_pem().map_err(crypto("writing the certificate"))?;
    write(cert_path, &pem)
}

/// `data` signed by the permissions CA as S/MIME, detached and in text mode: what sros2 writes
/// and what DDS Security's builtin access control reads.
fn smime_sign(cert: &X509, key: &PKey<Private>, data: &[u8]) -> Result<Vec<u8>, SecurityError> {
    let flags = Pkcs7Flags::DETACHED | Pkcs7Flags::TEXT;
    let certs = Stack::new().map_err(crypto("signing"))?;
    let p7 = Pkcs7::sign(cert, key, &certs, data, flags).map_err(crypto("signing"))?;
    p7.to_smime(data, flags).map_err(crypto("signing"))
}

/// An SROS2 keystore's root directory.
#[derive(Debug, Clone)]
pub struct Keystore {
    root: PathBuf,
}

impl Keystore {
    /// The keystore at `root`, if it is one.
    pub fn open(root: impl Into<PathBuf>) -> Result<Keystore, SecurityError> {
        let k = Keystore { root: root.into() };
        let needed = [
            k.public("identity_ca.cert.pem"),
            k.public("permissions_ca.cert.pem"),
            k.private("identity_ca.key.pem"),
            k.private("permissions_ca.key.pem"),
            k.enclaves().join("governance.p7s"),
        ];
        if needed.iter().all(|p| p.is_file()) {
            Ok(k)
        } else {
            Err(SecurityError::NotKeystore(k.root))
        }
    }

    /// Makes a keystore at `root` for domain `domain_id`, as `ros2 security create_keystore`
    /// does: one CA (`sros2CA`) in both roles, and the default governance (only authenticated
    /// participants; discovery, liveliness and data encrypted, every message signed) signed by
    /// it. What is already there is kept, so running it twice changes nothing.
    pub fn create(root: impl Into<PathBuf>, domain_id: u16) -> Result<Keystore, SecurityError> {
        let k = Keystore { root: root.into() };
        for d in [
            k.root.clone(),
            k.public_dir(),
            k.private_dir(),
            k.enclaves(),
        ] {
            mkdir(&d)?;
        }
        let roles = [
            (
                k.public("identity_ca.cert.pem"),
                k.private("identity_ca.key.pem"),
            ),
            (
                k.public("permissions_ca.cert.pem"),
                k.private("permissions_ca.key.pem"),
            ),
        ];
        if !roles.iter().all(|(c, key)| c.is_file() && key.is_file()) {
            let (key, cert) = key_and_cert(CA_NAME, None)?;
            write_key_cert(
                &key,
                &cert,
                &k.private("ca.key.pem"),
                &k.public("ca.cert.pem"),
            )?;
            for (c, key) in &roles {
                link(Path::new("ca.cert.pem"), c)?;
                link(Path::new("ca.key.pem"), key)?;
            }
        }
        let governance = k.enclaves().join("governance.xml");
        if !governance.is_file() {
            write(&governance, governance_xml(domain_id).as_bytes())?;
        }
        let signed = k.enclaves().join("governance.p7s");
        if !signed.is_file() {
            let (cert, key) = k.permissions_ca()?;
            write(&signed, &smime_sign(&cert, &key, &read(&governance)?)?)?;
        }
        Ok(k)
    }

    /// The root directory.
    pub fn root(&self) -> &Path {
        &self.root
    }

    fn public_dir(&self) -> PathBuf {
        self.root.join("public")
    }

    fn private_dir(&self) -> PathBuf {
        self.root.join("private")
    }

    fn public(&self, file: &str) -> PathBuf {
        self.public_dir().join(file)
    }

    fn private(&self, file: &str) -> PathBuf {
        self.private_dir().join(file)
    }

    fn enclaves(&self) -> PathBuf {
        self.root.join("enclaves")
    }

    fn ca(&self, role: &str) -> Result<(X509, PKey<Private>), SecurityError> {
        let cert_path = self.public(&format!("{role}_ca.cert.pem"));
        let cert =
            X509::from_pem(&read(&cert_path)?).map_err(crypto(cert_path.display().to_string()))?;
        let key_path = self.private(&format!("{role}_ca.key.pem"));
        let key = PKey::private_key_from_pem(&read(&key_path)?)
            .map_err(crypto(key_path.display().to_string()))?;
        Ok((cert, key))
    }

    fn permissions_ca(&self) -> Result<(X509, PKey<Private>), SecurityError> {
        self.ca("permissions")
    }

    /// The directory of enclave `name` (`/airswarm/station`).
    pub fn enclave_dir(&self, name: &str) -> Result<PathBuf, SecurityError> {
        if !valid_enclave_name(name) {
            return Err(SecurityError::EnclaveName(name.into()));
        }
        Ok(self.enclaves().join(name.trim_start_matches('/')))
    }

    /// Makes enclave `name` (`/airswarm/station`), as `ros2 security create_enclave` does: a key
    /// and certificate `CN=<name>` from the identity CA, links to the CAs and the governance,
    /// and permissions for `role` on domain `domain_id` signed by the permissions CA. An
    /// existing key and certificate are kept; the permissions are rewritten (a role can change).
    pub fn create_enclave(
        &self,
        name: &str,
        role: Role,
        domain_id: u16,
    ) -> Result<Enclave, SecurityError> {
        let dir = self.enclave_dir(name)?;
        mkdir(&dir)?;
        let back = relative_root(name);
        for f in ["identity_ca.cert.pem", "permissions_ca.cert.pem"] {
            link(&back.join("..").join("public").join(f), &dir.join(f))?;
        }
        link(&back.join("governance.p7s"), &dir.join("governance.p7s"))?;
        let (cert_path, key_path) = (dir.join("cert.pem"), dir.join("key.pem"));
        if !cert_path.is_file() || !key_path.is_file() {
            let (ca_cert, ca_key) = self.ca("identity")?;
            let (key, cert) = key_and_cert(name, Some((&ca_cert, &ca_key)))?;
            write_key_cert(&key, &cert, &key_path, &cert_path)?;
        }
        let permissions = permissions_xml(name, role, domain_id, std::time::SystemTime::now());
        let xml = dir.join("permissions.xml");
        write(&xml, permissions.as_bytes())?;
        let (cert, key) = self.permissions_ca()?;
        write(
            &dir.join("permissions.p7s"),
            &smime_sign(&cert, &key, permissions.as_bytes())?,
        )?;
        Ok(Enclave {
            name: name.into(),
            dir,
        })
    }

    /// The enclaves in the keystore (`/airswarm/station`, ...), sorted.
    pub fn enclave_names(&self) -> Vec<String> {
        let mut found = Vec::new();
        let mut stack = vec![self.enclaves()];
        while let Some(d) = stack.pop() {
            let Ok(entries) = std::fs::read_dir(&d) else {
                continue;
            };
            for e in entries.flatten() {
                let p = e.path();
                if e.file_type().is_ok_and(|t| t.is_dir()) {
                    stack.push(p);
                } else if e.file_name() == "key.pem" {
                    if let Ok(rel) = d.strip_prefix(self.enclaves()) {
                        found.push(format!("/{}", rel.display()));
                    }
                }
            }
        }
        found.sort();
        found
    }

    /// Enclave `name`, checked (`Enclave::check`).
    pub fn enclave(&self, name: &str) -> Result<Enclave, SecurityError> {
        let dir = self.enclave_dir(name)?;
        if !dir.join("cert.pem").exists() {
            let present = self.enclave_names();
            return Err(SecurityError::NoEnclave {
                keystore: self.root.clone(),
                enclave: name.into(),
                dir,
                present: if present.is_empty() {
                    "none".into()
                } else {
                    present.join(", ")
                },
            });
        }
        let e = Enclave {
            name: name.into(),
            dir,
        };
        e.check()?;
        Ok(e)
    }
}

/// `../` from an enclave's directory back to `enclaves/`.
fn relative_root(name: &str) -> PathBuf {
    let depth = name.trim_matches('/').split('/').count();
    (0..depth).map(|_| "..").collect()
}

/// rcl's rule for enclave names: an absolute ROS 2 namespace.
pub fn valid_enclave_name(name: &str) -> bool {
    name.starts_with('/')
        && name.len() > 1
        && !name.ends_with('/')
        && name[1..].split('/').all(crate::valid_namespace)
}

/// A participant's security files: the directory rcl hands to DDS (`cert.pem`, `key.pem`,
/// `identity_ca.cert.pem`, `permissions_ca.cert.pem`, `governance.p7s`, `permissions.p7s`).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Enclave {
    /// Its name (`/airswarm/station`).
    pub name: String,
    /// Its directory.
    pub dir: PathBuf,
}

impl Enclave {
    fn file(&self, f: &str) -> PathBuf {
        self.dir.join(f)
    }

    /// Checks what DDS would otherwise refuse with a vaguer message, or not at all: every file
    /// readable, both certificates valid now, the identity certificate issued by the identity
    /// CA and matching the private key, governance and permissions signed by the permissions
    /// CA.
    pub fn check(&self) -> Result<(), SecurityError> {
        let cert_of = |f: &str| -> Result<(PathBuf, X509), SecurityError> {
            let p = self.file(f);
            let c = X509::from_pem(&read(&p)?).map_err(|e| SecurityError::Invalid {
                path: p.clone(),
                why: format!("not a PEM certificate ({e})"),
            })?;
            Ok((p, c))
        };
        let (id_ca_path, id_ca) = cert_of("identity_ca.cert.pem")?;
        let (perm_ca_path, perm_ca) = cert_of("permissions_ca.cert.pem")?;
        let (cert_path, cert) = cert_of("cert.pem")?;
        let now = Asn1Time::days_from_now(0).map_err(crypto("the time"))?;
        for (p, c) in [
            (&id_ca_path, &id_ca),
            (&perm_ca_path, &perm_ca),
            (&cert_path, &cert),
        ] {
            if c.not_before() > now || c.not_after() < now {
                return Err(SecurityError::Expired {
                    path: p.clone(),
                    subject: subject(c),
                    not_before: c.not_before().to_string(),
                    not_after: c.not_after().to_string(),
                });
            }
        }
        let ca_key = id_ca
            .public_key()
            .map_err(crypto("the identity CA's key"))?;
        if !cert.verify(&ca_key).unwrap_or(false) {
            return Err(SecurityError::Invalid {
                path: cert_path,
                why: format!(
                    "certificate {} was not issued by the identity CA {} ({})",
                    subject(&cert),
                    subject(&id_ca),
                    id_ca_path.display()
                ),
            });
        }
        let key_path = self.file("key.pem");
        let key =
            PKey::private_key_from_pem(&read(&key_path)?).map_err(|e| SecurityError::Invalid {
                path: key_path.clone(),
                why: format!("not an unencrypted PEM private key ({e})"),
            })?;
        let public = cert.public_key().map_err(crypto("the certificate's key"))?;
        if !key.public_eq(&public) {
            return Err(SecurityError::Invalid {
                path: key_path,
                why: format!(
                    "this key is not the one certificate {} holds",
                    subject(&cert)
                ),
            });
        }
        for f in ["governance.p7s", "permissions.p7s"] {
            verify_signed(&self.file(f), &perm_ca)?;
        }
        Ok(())
    }
}

fn subject(c: &X509) -> String {
    c.subject_name()
        .entries()
        .map(|e| {
            let k = e.object().nid().short_name().unwrap_or("?");
            let v = String::from_utf8_lossy(e.data().as_slice());
            format!("{k}={v}")
        })
        .collect::<Vec<_>>()
        .join(",")
}

/// Checks that the S/MIME file at `path` is signed by `ca`.
fn verify_signed(path: &Path, ca: &X509) -> Result<(), SecurityError> {
    let bytes = read(path)?;
    let invalid = |why: String| SecurityError::Invalid {
        path: path.to_path_buf(),
        why,
    };
    let (p7, content) =
        Pkcs7::from_smime(&bytes).map_err(|e| invalid(format!("not an S/MIME document ({e})")))?;
    let mut store = X509StoreBuilder::new().map_err(crypto("a certificate store"))?;
    store
        .add_cert(ca.clone())
        .map_err(crypto("a certificate store"))?;
    let store = store.build();
    let certs = Stack::new().map_err(crypto("a certificate stack"))?;
    let mut out = Vec::new();
    p7.verify(
        &certs,
        &store,
        content.as_deref(),
        Some(&mut out),
        Pkcs7Flags::empty(),
    )
    .map_err(|e| {
        invalid(format!(
            "not signed by the permissions CA {} ({e})",
            subject(ca)
        ))
    })
}

/// sros2's default governance for `domain_id`.
pub fn governance_xml(domain_id: u16) -> String {
    format!(
        r#"<?xml version="1.0" encoding="UTF-8"?>
<dds xmlns:xsi="http://www.w3.org/2001/XMLSchema-instance" xsi:noNamespaceSchemaLocation="http://www.omg.org/spec/DDS-SECURITY/20170901/omg_shared_ca_governance.xsd">
  <domain_access_rules>
    <domain_rule>
      <domains>
        <id>{domain_id}</id>
      </domains>
      <allow_unauthenticated_participants>false</allow_unauthenticated_participants>
      <enable_join_access_control>true</enable_join_access_control>
      <discovery_protection_kind>ENCRYPT</discovery_protection_kind>
      <liveliness_protection_kind>ENCRYPT</liveliness_protection_kind>
      <rtps_protection_kind>SIGN</rtps_protection_kind>
      <topic_access_rules>
        <topic_rule>
          <topic_expression>*</topic_expression>
          <enable_discovery_protection>true</enable_discovery_protection>
          <enable_liveliness_protection>true</enable_liveliness_protection>
          <enable_read_access_control>true</enable_read_access_control>
          <enable_write_access_control>true</enable_write_access_control>
          <metadata_protection_kind>ENCRYPT</metadata_protection_kind>
          <data_protection_kind>ENCRYPT</data_protection_kind>
        </topic_rule>
      </topic_access_rules>
    </domain_rule>
  </domain_access_rules>
</dds>
"#
    )
}

/// sros2's default policy (topics, services and actions `/*`, every permission) as its
/// permissions template expands it: each of these both published and subscribed.
const OPERATOR_TOPICS: &[&str] = &[
    "rq/*/_action/cancel_goalRequest",
    "rq/*/_action/get_resultRequest",
    "rq/*/_action/send_goalRequest",
    "rq/*Request",
    "rr/*/_action/cancel_goalReply",
    "rr/*/_action/get_resultReply",
    "rr/*/_action/send_goalReply",
    "rr/*Reply",
    "rt/*",
    "rt/*/_action/feedback",
    "rt/*/_action/status",
    "ros_discovery_info",
];

/// The DDS topics (with ROS 2's `rt/`, `rq/`, `rr/` prefixes) an enclave in `role` may publish
/// and subscribe to; `ros_discovery_info` is ROS 2's graph topic, which sros2 grants for the
/// RMWs that use it.
fn grants(role: Role) -> (Vec<&'static str>, Vec<&'static str>) {
    match role {
        Role::Operator => (OPERATOR_TOPICS.to_vec(), OPERATOR_TOPICS.to_vec()),
        // Reads everything; writes only what every ROS 2 node publishes about itself.
        Role::Observer => (
            vec!["ros_discovery_info", "rt/parameter_events", "rt/rosout"],
            vec!["ros_discovery_info", "rt/*"],
        ),
    }
}

fn xml_escape(s: &str) -> String {
    s.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
        .replace('"', "&quot;")
}

/// The permissions of enclave `name` in `role` on `domain_id`, valid from `now` for as long
/// as its certificate; anything not granted is denied.
pub fn permissions_xml(
    name: &str,
    role: Role,
    domain_id: u16,
    now: std::time::SystemTime,
) -> String {
    let (publish, subscribe) = grants(role);
    let topics = |list: &[&str]| {
        list.iter()
            .map(|t| format!("            <topic>{t}</topic>\n"))
            .collect::<String>()
    };
    let secs = now
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_secs());
    let name = xml_escape(name);
    format!(
        r#"<?xml version="1.0" encoding="UTF-8"?>
<dds xmlns:xsi="http://www.w3.org/2001/XMLSchema-instance" xsi:noNamespaceSchemaLocation="http://www.omg.org/spec/DDS-SECURITY/20170901/omg_shared_ca_permissions.xsd">
  <permissions>
    <grant name="{name}">
      <subject_name>CN={name}</subject_name>
      <validity>
        <not_before>{}</not_before>
        <not_after>{}</not_after>
      </validity>
      <allow_rule>
        <domains>
          <id>{domain_id}</id>
        </domains>
        <publish>
          <topics>
{}          </topics>
        </publish>
        <subscribe>
          <topics>
{}          </topics>
        </subscribe>
      </allow_rule>
      <default>DENY</default>
    </grant>
  </permissions>
</dds>
"#,
        iso_utc(secs),
        iso_utc(secs + u64::from(VALID_DAYS) * 86_400),
        topics(&publish),
        topics(&subscribe),
    )
}

/// Seconds since 1970 as `YYYY-MM-DDTHH:MM:SS` (UTC), the form permissions' validity takes.
fn iso_utc(secs: u64) -> String {
    let (days, rem) = ((secs / 86_400) as i64, secs % 86_400);
    // Howard Hinnant's civil-from-days.
    let z = days + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z - era * 146_097;
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let d = doy - (153 * mp + 2) / 5 + 1;
    let m = if mp < 10 { mp + 3 } else { mp - 9 };
    let y = yoe + era * 400 + i64::from(m <= 2);
    format!(
        "{y:04}-{m:02}-{d:02}T{:02}:{:02}:{:02}",
        rem / 3600,
        rem / 60 % 60,
        rem % 60
    )
}

/// Where a process's enclave comes from: its flags, else rcl's environment variables.
#[derive(Debug, Clone, Default)]
pub struct SecurityArgs {
    /// `--ros-keystore`: secure with this keystore (always enforced).
    pub keystore: Option<PathBuf>,
    /// `--ros-enclave`: the enclave in it.
    pub enclave: Option<String>,
}

/// rcl's variables, read once.
#[derive(Debug, Clone, Default)]
pub struct SecurityEnv {
    /// `ROS_SECURITY_ENABLE`.
    pub enable: Option<String>,
    /// `ROS_SECURITY_STRATEGY`.
    pub strategy: Option<String>,
    /// `ROS_SECURITY_KEYSTORE`.
    pub keystore: Option<String>,
    /// `ROS_SECURITY_ENCLAVE_OVERRIDE`.
    pub enclave_override: Option<String>,
}

impl SecurityEnv {
    /// This process's environment.
    pub fn from_process() -> SecurityEnv {
        let v = |k: &str| std::env::var(k).ok();
        SecurityEnv {
            enable: v("ROS_SECURITY_ENABLE"),
            strategy: v("ROS_SECURITY_STRATEGY"),
            keystore: v("ROS_SECURITY_KEYSTORE"),
            enclave_override: v("ROS_SECURITY_ENCLAVE_OVERRIDE"),
        }
    }
}

/// What a process's security resolved to.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Secured {
    /// No security asked for: an open domain.
    Open,
    /// This enclave, checked.
    Enclave(Enclave),
    /// rcl's permissive strategy found no usable enclave and runs open, as rcl does; the
    /// reason is for the warning the caller must print.
    PermissiveOpen(String),
}

/// The enclave a process uses, as rcl finds it: `--ros-keystore` (always enforced), else
/// `ROS_SECURITY_ENABLE=true` with `ROS_SECURITY_KEYSTORE`; the enclave is
/// `ROS_SECURITY_ENCLAVE_OVERRIDE`, else `--ros-enclave`, else `default_enclave`. Missing or
/// invalid files are an error, except under rcl's permissive strategy (`ROS_SECURITY_ENABLE`
/// without `ROS_SECURITY_STRATEGY=Enforce`), which runs open and says so.
pub fn resolve(
    args: &SecurityArgs,
    env: &SecurityEnv,
    default_enclave: &str,
) -> Result<Secured, SecurityError> {
    let enclave_name = env
        .enclave_override
        .clone()
        .or_else(|| args.enclave.clone())
        .unwrap_or_else(|| default_enclave.to_string());
    if let Some(root) = &args.keystore {
        return Ok(Secured::Enclave(
            Keystore::open(root)?.enclave(&enclave_name)?,
        ));
    }
    if env.enable.as_deref() != Some("true") {
        return Ok(Secured::Open);
    }
    let enforce = env.strategy.as_deref() == Some("Enforce");
    let found = match &env.keystore {
        None => Err(SecurityError::Enforced(
            "ROS_SECURITY_KEYSTORE is not set".into(),
        )),
        Some(root) => Keystore::open(root).and_then(|k| k.enclave(&enclave_name)),
    };
    match found {
        Ok(e) => Ok(Secured::Enclave(e)),
        Err(e) if enforce => Err(e),
        Err(e) => Ok(Secured::PermissiveOpen(e.to_string())),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn scratch(name: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("airswarm-sec-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        d
    }

    #[test]
    fn a_new_keystore_s_enclave_passes_its_checks_and_resolves() {
        let root = scratch("ok");
        let k = Keystore::create(&root, 7).unwrap();
        let e = k
            .create_enclave("/airswarm/station", Role::Operator, 7)
            .unwrap();
        e.check().unwrap();
        assert_eq!(k.enclave_names(), vec!["/airswarm/station".to_string()]);
        let args = SecurityArgs {
            keystore: Some(root.clone()),
            enclave: None,
        };
        let got = resolve(&args, &SecurityEnv::default(), "/airswarm/station").unwrap();
        assert_eq!(got, Secured::Enclave(e.clone()));
        // rcl's variables find the same enclave; the override wins over the flag.
        let env = SecurityEnv {
            enable: Some("true".into()),
            strategy: Some("Enforce".into()),
            keystore: Some(root.display().to_string()),
            enclave_override: Some("/airswarm/station".into()),
        };
        let flags = SecurityArgs {
            keystore: None,
            enclave: Some("/nope".into()),
        };
        assert_eq!(resolve(&flags, &env, "/x").unwrap(), Secured::Enclave(e));
        let gov = std::fs::read_to_string(root.join("enclaves/governance.xml")).unwrap();
        assert!(gov.contains("<id>7</id>"));
        let _ = std::fs::remove_dir_all(&root);
    }

    #[test]
    fn a_missing_enclave_a_foreign_certificate_and_a_tampered_permission_are_refused() {
        let root = scratch("bad");
        let k = Keystore::create(&root, 0).unwrap();
        let args = SecurityArgs {
            keystore: Some(root.clone()),
            enclave: Some("/airswarm/station".into()),
        };
        let err = resolve(&args, &SecurityEnv::default(), "/x").unwrap_err();
        assert!(matches!(err, SecurityError::NoEnclave { .. }), "{err}");
        let e = k
            .create_enclave("/airswarm/station", Role::Observer, 0)
            .unwrap();
        // A certificate from another keystore's CA.
        let other = scratch("other");
        let o = Keystore::create(&other, 0)
            .unwrap()
            .create_enclave("/airswarm/station", Role::Operator, 0)
            .unwrap();
        std::fs::copy(o.dir.join("cert.pem"), e.dir.join("cert.pem")).unwrap();
        let err = e.check().unwrap_err();
        assert!(
            err.to_string().contains("not issued by the identity CA"),
            "{err}"
        );
        // Back to its own certificate, then its permissions edited after signing.
        std::fs::remove_file(e.dir.join("cert.pem")).unwrap();
        k.create_enclave("/airswarm/station", Role::Observer, 0)
            .unwrap();
        e.check().unwrap();
        let p = e.dir.join("permissions.p7s");
        let signed = std::fs::read_to_string(&p).unwrap();
        std::fs::write(&p, signed.replace("rt/rosout", "rt/*")).unwrap();
        let err = e.check().unwrap_err();
        assert!(
            err.to_string().contains("not signed by the permissions CA"),
            "{err}"
        );
        // Permissive rcl runs open and says why; enforcing rcl refuses.
        let mut env = SecurityEnv {
            enable: Some("true".into()),
            strategy: None,
            keystore: Some(root.display().to_string()),
            enclave_override: None,
        };
        let none = SecurityArgs::default();
        assert!(matches!(
            resolve(&none, &env, "/airswarm/station").unwrap(),
            Secured::PermissiveOpen(_)
        ));
        env.strategy = Some("Enforce".into());
        assert!(resolve(&none, &env, "/airswarm/station").is_err());
        let _ = std::fs::remove_dir_all(&root);
        let _ = std::fs::remove_dir_all(&other);
    }

    #[test]
    fn enclave_names_and_dates_follow_rcl_and_xml() {
        assert!(valid_enclave_name("/airswarm/station"));
        assert!(valid_enclave_name("/a"));
        for bad in ["", "/", "airswarm", "/a/", "/a//b", "/1a", "/a-b"] {
            assert!(!valid_enclave_name(bad), "{bad}");
        }
        assert_eq!(iso_utc(0), "1970-01-01T00:00:00");
        assert_eq!(iso_utc(1_798_150_000), "2026-12-24T22:06:40");
        assert_eq!(relative_root("/a/b"), PathBuf::from("../.."));
    }
}
