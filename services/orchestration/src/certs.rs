//! The fleet's certificates (issues 13 and 29): a fleet CA and one certificate per service, the
//! way SROS2 keeps a keystore. `omnirange certs` writes the CA (its key in `ca/`, which never
//! leaves the machine that ran it) and **one bundle per host** under `hosts/`: the CA
//! certificate plus that host's own key pairs, so a robot never holds another robot's or the
//! router's key. Only the router's certificate carries server names (across hosts it is the
//! one every service connects to); a certificate is valid for a configurable number of days
//! (default 365) and `omnirange certs --renew` issues every service a fresh one from the same
//! CA. Keys are created 0600 inside 0700 folders (`files::write_durable`).
//!
//! `omnirange run --secure` on one host writes a flat folder instead ([`write_flat`]): every
//! service there is a peer that listens, so every certificate names `localhost` and
//! `127.0.0.1`.

use crate::error::{OnCertificate, Result, usage};
use fleet::error::{FileOp, OnFile};
use fleet::security::{CLIENT, ROUTER};
use rcgen::{BasicConstraints, CertificateParams, DnType, IsCa, Issuer, KeyPair, SanType};
use std::path::Path;

/// Days a certificate is valid by default.
pub const DEFAULT_VALID_DAYS: u32 = 365;

/// The CA's common name.
const CA_NAME: &str = "omnirange fleet CA";

/// The base station's bundle: the aggregator, the router and the recorder.
pub const BASE_BUNDLE: &str = "base";

/// Creates `dir` (and its parents) with mode 0700.
fn private_dir(dir: &Path) -> Result<()> {
    use std::os::unix::fs::DirBuilderExt as _;
    std::fs::DirBuilder::new()
        .recursive(true)
        .mode(0o700)
        .create(dir)
        .on_file(FileOp::Create, dir)?;
    Ok(())
}

/// (year, month, day) of a day counted from 1970-01-01 (the proleptic Gregorian calendar).
fn civil_of_days(days: i64) -> (i32, u8, u8) {
    let z = days + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z.rem_euclid(146_097);
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let day = (doy - (153 * mp + 2) / 5 + 1) as u8;
    let month = if mp < 10 { mp + 3 } else { mp - 9 } as u8;
    let year = (yoe + era * 400 + i64::from(month <= 2)) as i32;
    (year, month, day)
}

/// Today's day number since 1970-01-01 (UTC).
fn today() -> i64 {
    (fleet::now_ns() / 86_400_000_000_000) as i64
}

/// Valid from yesterday (a host's clock a little behind) for `valid_days` days.
fn set_validity(params: &mut CertificateParams, valid_days: u32) {
    let date = |d: i64| {
        let (y, m, day) = civil_of_days(d);
        rcgen::date_time_ymd(y, m, day)
    };
    params.not_before = date(today() - 1);
    params.not_after = date(today() + i64::from(valid_days));
}

fn ca_params(valid_days: u32) -> Result<CertificateParams> {
    let mut ca = CertificateParams::new(Vec::<String>::new()).on_certificate(|| "the CA's certificate".into())?;
    ca.is_ca = IsCa::Ca(BasicConstraints::Unconstrained);
    ca.distinguished_name.push(DnType::CommonName, CA_NAME);
    // The CA outlives the certificates it signs, so that `--renew` keeps it.
    set_validity(&mut ca, valid_days.saturating_mul(10));
    Ok(ca)
}

/// A new CA: its certificate (PEM), its key and the issuer that signs with it.
fn new_ca(valid_days: u32) -> Result<(String, KeyPair, Issuer<'static, KeyPair>)> {
    let key = KeyPair::generate().on_certificate(|| "the CA's key".into())?;
    let params = ca_params(valid_days)?;
    let cert = params.self_signed(&key).on_certificate(|| "signing the CA".into())?;
    let key_pem = key.serialize_pem();
    let signer = KeyPair::from_pem(&key_pem).on_certificate(|| "the CA key".into())?;
    Ok((cert.pem(), key, Issuer::new(params, signer)))
}

/// One service's certificate and key (PEM), signed by `issuer`, naming `sans` (DNS names or
/// IP addresses; none for a service that only connects).
fn issue(issuer: &Issuer<'_, KeyPair>, name: &str, sans: &[String], valid_days: u32) -> Result<(String, String)> {
    let key = KeyPair::generate().on_certificate(|| format!("{name}'s key"))?;
    let dns: Vec<String> = sans
        .iter()
        .filter(|h| h.parse::<std::net::IpAddr>().is_err())
        .cloned()
        .collect();
    let mut params = CertificateParams::new(dns).on_certificate(|| format!("{name}'s certificate"))?;
    for ip in sans.iter().filter_map(|h| h.parse::<std::net::IpAddr>().ok()) {
        params.subject_alt_names.push(SanType::IpAddress(ip));
    }
    params.distinguished_name.push(DnType::CommonName, name);
    set_validity(&mut params, valid_days);
    let cert = params
        .signed_by(&key, issuer)
        .on_certificate(|| format!("signing {name}"))?;
    Ok((cert.pem(), key.serialize_pem()))
}

/// Writes `dir/<name>.pem` and `dir/<name>.key` (0600).
fn write_pair(dir: &Path, name: &str, (cert, key): &(String, String)) -> Result<()> {
    let cert_path = dir.join(format!("{name}.pem"));
    write_file(&cert_path, cert.as_bytes(), 0o644)?;
    let key_path = dir.join(format!("{name}.key"));
    write_file(&key_path, key.as_bytes(), 0o600)
}

/// Writes `bytes` to `path` durably with `mode` (`files::write_durable`).
fn write_file(path: &Path, bytes: &[u8], mode: u32) -> Result<()> {
    Ok(fleet::files::write_durable(path, bytes, mode).on_file(FileOp::Write, path)?)
}

fn router_names(hosts: &[String]) -> Vec<String> {
    let mut names = vec!["localhost".to_owned(), "127.0.0.1".to_owned()];
    names.extend(hosts.iter().cloned());
    names
}

/// Which host bundle a service's certificate goes to: a robot's service to `robot-<id>`, the
/// aggregator, the router and the recorder to `base`, the outside client to `client`.
pub fn bundle_of(name: &str) -> String {
    for prefix in ["trainer-", "ranger-"] {
        if let Some(id) = name.strip_prefix(prefix) {
            return format!("robot-{id}");
        }
    }
    if name == CLIENT {
        CLIENT.to_owned()
    } else {
        BASE_BUNDLE.to_owned()
    }
}

/// The services of each bundle, in `names`' order.
fn bundles(names: &[String]) -> Vec<(String, Vec<String>)> {
    let mut out: Vec<(String, Vec<String>)> = Vec::new();
    for name in names {
        let bundle = bundle_of(name);
        match out.iter_mut().find(|(b, _)| *b == bundle) {
            Some((_, members)) => members.push(name.clone()),
            None => out.push((bundle, vec![name.clone()])),
        }
    }
    out
}

/// Every host's bundle under `dir/hosts/`, signed by `issuer`.
fn write_host_bundles(
    dir: &Path,
    ca_pem: &str,
    issuer: &Issuer<'_, KeyPair>,
    names: &[String],
    hosts: &[String],
    valid_days: u32,
) -> Result<()> {
    for (bundle, members) in bundles(names) {
        // One host's folder: `ca.pem` plus each member's key pair.
        let host_dir = dir.join("hosts").join(bundle);
        private_dir(&host_dir)?;
        write_file(&host_dir.join("ca.pem"), ca_pem.as_bytes(), 0o644)?;
        for name in &members {
            let sans: Vec<String> = if name == ROUTER {
                router_names(hosts)
            } else {
                Vec::new()
            };
            write_pair(&host_dir, name, &issue(issuer, name, &sans, valid_days)?)?;
        }
    }
    Ok(())
}

/// `omnirange certs`: a new CA in `dir/ca/` (`ca.pem`, `ca.key`: keep it off the robots) and
/// `dir/hosts/<bundle>/` for every host (see [`bundle_of`]). The router's certificate is valid
/// for `hosts` plus `localhost` and `127.0.0.1`.
pub fn write_bundles(dir: &Path, names: &[String], hosts: &[String], valid_days: u32) -> Result<()> {
    let ca_dir = dir.join("ca");
    private_dir(&ca_dir)?;
    let (ca_pem, ca_key, issuer) = new_ca(valid_days)?;
    write_file(&ca_dir.join("ca.pem"), ca_pem.as_bytes(), 0o644)?;
    write_file(&ca_dir.join("ca.key"), ca_key.serialize_pem().as_bytes(), 0o600)?;
    write_host_bundles(dir, &ca_pem, &issuer, names, hosts, valid_days)
}

/// `omnirange certs --renew`: every service a fresh key pair and certificate from the CA in
/// `dir/ca/` (hosts holding the old ones keep working until those expire).
pub fn renew_bundles(dir: &Path, names: &[String], hosts: &[String], valid_days: u32) -> Result<()> {
    let ca_dir = dir.join("ca");
    let read = |name: &str| {
        let path = ca_dir.join(name);
        std::fs::read_to_string(&path)
            .map_err(|e| usage!("--renew needs {} (from `omnirange certs`): {e}", path.display()))
    };
    let (ca_pem, ca_key_pem) = (read("ca.pem")?, read("ca.key")?);
    let key = KeyPair::from_pem(&ca_key_pem).on_certificate(|| "the CA key".into())?;
    let params = ca_params(valid_days)?;
    // The same name and key: certificates signed now verify against the CA certificate hosts have.
    let issuer = Issuer::new(params, key);
    if !ca_pem.contains("BEGIN CERTIFICATE") {
        return Err(usage!("{}: not a PEM certificate", ca_dir.join("ca.pem").display()));
    }
    write_host_bundles(dir, &ca_pem, &issuer, names, hosts, valid_days)
}

/// `omnirange run --secure` on one host: `dir/ca.pem` (the CA's key is not kept) and every
/// service's key pair in `dir`, each certificate valid for `localhost` and `127.0.0.1` (every
/// service listens in the peer mesh).
pub fn write_flat(dir: &Path, names: &[String], valid_days: u32) -> Result<()> {
    private_dir(dir)?;
    let (ca_pem, _key, issuer) = new_ca(valid_days)?;
    write_file(&dir.join("ca.pem"), ca_pem.as_bytes(), 0o644)?;
    let local = ["localhost".to_owned(), "127.0.0.1".to_owned()];
    for name in names {
        write_pair(dir, name, &issue(&issuer, name, &local, valid_days)?)?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn civil_dates_match_known_days() {
        assert_eq!(civil_of_days(0), (1970, 1, 1));
        assert_eq!(civil_of_days(11_016), (2000, 2, 29));
        assert_eq!(civil_of_days(20_806), (2026, 12, 19));
    }

    #[test]
    fn each_host_gets_its_own_keys_only_and_a_renewal_keeps_the_ca() {
        let dir = std::env::temp_dir().join(format!("omr-certs-{}-{}", std::process::id(), fleet::now_ns()));
        let names: Vec<String> = ["aggregator", "trainer-t1", "ranger-r1", "client", "observer", "router"]
            .map(String::from)
            .to_vec();
        write_bundles(&dir, &names, &["10.0.0.5".into()], 30).expect("bundles");
        let files = |bundle: &str| {
            let mut f: Vec<String> = std::fs::read_dir(dir.join("hosts").join(bundle))
                .expect("bundle")
                .filter_map(|e| e.ok().map(|e| e.file_name().to_string_lossy().into_owned()))
                .collect();
            f.sort();
            f
        };
        assert_eq!(files("robot-r1"), ["ca.pem", "ranger-r1.key", "ranger-r1.pem"]);
        assert_eq!(files("robot-t1"), ["ca.pem", "trainer-t1.key", "trainer-t1.pem"]);
        assert!(files("base").contains(&"router.key".to_owned()));
        use std::os::unix::fs::PermissionsExt as _;
        let mode = |p: &Path| std::fs::metadata(p).expect("meta").permissions().mode() & 0o777;
        assert_eq!(mode(&dir.join("hosts/robot-r1/ranger-r1.key")), 0o600);
        assert_eq!(mode(&dir.join("hosts/robot-r1")), 0o700);
        assert_eq!(mode(&dir.join("ca/ca.key")), 0o600);
        // Renewal: new keys, the same CA certificate.
        let old_key = std::fs::read(dir.join("hosts/robot-r1/ranger-r1.key")).expect("key");
        let ca = std::fs::read(dir.join("hosts/robot-r1/ca.pem")).expect("ca");
        renew_bundles(&dir, &names, &[], 30).expect("renew");
        assert_ne!(
            std::fs::read(dir.join("hosts/robot-r1/ranger-r1.key")).expect("key"),
            old_key
        );
        assert_eq!(std::fs::read(dir.join("hosts/robot-r1/ca.pem")).expect("ca"), ca);
        std::fs::remove_dir_all(&dir).expect("clean up");
    }
}
