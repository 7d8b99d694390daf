//! A run's certificate authority and its hosts' certificates (`encircle certs`, and the plant's
//! launcher when it starts every host itself): one CA per run, and per host a certificate and
//! key that the CA signs, for both ends of a TLS connection (server and client). rcgen is
//! already in the build (Zenoh's TLS links use it), so this adds no crate; the keys are ECDSA
//! P-256, which rustls takes.

use std::io::Write;
use std::os::unix::fs::OpenOptionsExt;
use std::path::{Path, PathBuf};

use rcgen::{
    BasicConstraints, CertificateParams, DnType, ExtendedKeyUsagePurpose, IsCa, Issuer, KeyPair,
    KeyUsagePurpose,
};

/// The CA's certificate, which every host trusts.
pub const CA_CERT: &str = "ca.pem";
/// The CA's key: it signs the hosts' certificates, and no host needs it.
pub const CA_KEY: &str = "ca.key";

/// Makes (or replaces) in `dir` the CA of run `run` and a certificate for each of `hosts`;
/// returns the files written. The keys are readable by their owner only.
pub fn make(dir: &Path, run: &str, hosts: &[String]) -> Result<Vec<PathBuf>, String> {
    std::fs::create_dir_all(dir).map_err(|e| format!("{}: {e}", dir.display()))?;
    let e = |e: rcgen::Error| format!("cannot make the certificates: {e}");
    let ca_key = KeyPair::generate().map_err(e)?;
    let mut ca = CertificateParams::new(Vec::<String>::new()).map_err(e)?;
    ca.is_ca = IsCa::Ca(BasicConstraints::Constrained(0));
    ca.key_usages = vec![KeyUsagePurpose::KeyCertSign, KeyUsagePurpose::CrlSign];
    ca.distinguished_name
        .push(DnType::CommonName, format!("encircle run {run} CA"));
    let ca_cert = ca.self_signed(&ca_key).map_err(e)?;
    let mut written = vec![
        write(dir, CA_CERT, &ca_cert.pem(), false)?,
        write(dir, CA_KEY, &ca_key.serialize_pem(), true)?,
    ];
    let issuer = Issuer::new(ca, ca_key);
    for name in hosts {
        let key = KeyPair::generate().map_err(e)?;
        let sans = vec![name.clone(), "localhost".into(), "127.0.0.1".into()];
        let mut params = CertificateParams::new(sans).map_err(e)?;
        params
            .distinguished_name
            .push(DnType::CommonName, name.clone());
        params.key_usages = vec![KeyUsagePurpose::DigitalSignature];
        params.extended_key_usages = vec![
            ExtendedKeyUsagePurpose::ServerAuth,
            ExtendedKeyUsagePurpose::ClientAuth,
        ];
        let cert = params.signed_by(&key, &issuer).map_err(e)?;
        written.push(write(dir, &format!("{name}.pem"), &cert.pem(), false)?);
        written.push(write(
            dir,
            &format!("{name}.key"),
            &key.serialize_pem(),
            true,
        )?);
    }
    Ok(written)
}

/// Writes `text` to `dir/name`, replacing it; a key with mode 0600.
fn write(dir: &Path, name: &str, text: &str, secret: bool) -> Result<PathBuf, String> {
    let path = dir.join(name);
    let _ = std::fs::remove_file(&path);
    let mut f = std::fs::OpenOptions::new()
        .write(true)
        .create_new(true)
        .mode(if secret { 0o600 } else { 0o644 })
        .open(&path)
        .map_err(|e| format!("{}: {e}", path.display()))?;
    f.write_all(text.as_bytes())
        .map_err(|e| format!("{}: {e}", path.display()))?;
    Ok(path)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_ca_and_one_certificate_per_host_with_private_keys() {
        let dir = std::env::temp_dir().join(format!("encircle-certs-{}", std::process::id()));
        let files = make(&dir, "r1", &["sim".into(), "uav1".into()]).unwrap();
        assert_eq!(files.len(), 6);
        for f in &files {
            let text = std::fs::read_to_string(f).unwrap();
            assert!(text.starts_with("-----BEGIN"), "{}", f.display());
        }
        use std::os::unix::fs::PermissionsExt;
        let mode = std::fs::metadata(dir.join("uav1.key"))
            .unwrap()
            .permissions()
            .mode();
        assert_eq!(mode & 0o777, 0o600);
        let _ = std::fs::remove_dir_all(&dir);
    }
}
