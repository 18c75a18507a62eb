//! The bridge over TLS with client certificates, on loopback: a test CA (rcgen), a certificate
//! for the bridge and one for the client. The bridge serves ctl (the policy `mutual-tls`, no
//! `--allow-insecure`); a client with a certificate of that CA reaches it, and one without a
//! client certificate is refused at the handshake (it never finds the bridge).

use rcgen::{
    BasicConstraints, CertificateParams, DnType, ExtendedKeyUsagePurpose, IsCa, Issuer, KeyPair,
    KeyUsagePurpose,
};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

const BRIDGE: &str = env!("CARGO_BIN_EXE_robotctl-bridge");

/// Writes ca.pem, and `<name>.pem` / `<name>.key` for each leaf, signed by the CA.
fn make_pki(dir: &Path, leaves: &[&str]) {
    let mut ca = CertificateParams::new(Vec::<String>::new()).unwrap();
    ca.is_ca = IsCa::Ca(BasicConstraints::Unconstrained);
    ca.distinguished_name
        .push(DnType::CommonName, "robotctl test CA");
    ca.key_usages = vec![
        KeyUsagePurpose::KeyCertSign,
        KeyUsagePurpose::CrlSign,
        KeyUsagePurpose::DigitalSignature,
    ];
    let ca_key = KeyPair::generate().unwrap();
    let ca_cert = ca.self_signed(&ca_key).unwrap();
    std::fs::write(dir.join("ca.pem"), ca_cert.pem()).unwrap();
    let issuer = Issuer::new(ca, ca_key);
    for name in leaves {
        let mut p =
            CertificateParams::new(vec!["localhost".to_string(), "127.0.0.1".to_string()]).unwrap();
        p.distinguished_name.push(DnType::CommonName, *name);
        p.key_usages = vec![KeyUsagePurpose::DigitalSignature];
        p.extended_key_usages = vec![
            ExtendedKeyUsagePurpose::ServerAuth,
            ExtendedKeyUsagePurpose::ClientAuth,
        ];
        p.use_authority_key_identifier_extension = true;
        let key = KeyPair::generate().unwrap();
        let cert = p.signed_by(&key, &issuer).unwrap();
        std::fs::write(dir.join(format!("{name}.pem")), cert.pem()).unwrap();
        std::fs::write(dir.join(format!("{name}.key")), key.serialize_pem()).unwrap();
    }
}

fn tls_config(
    dir: &Path,
    file: &str,
    listen: &[String],
    connect: &[String],
    cert: Option<&str>,
) -> PathBuf {
    let p = |f: &str| serde_json::to_string(dir.join(f).to_str().unwrap()).unwrap();
    // Without a certificate of its own: a TLS client that presents none.
    let mut tls = format!(
        "root_ca_certificate: {}, enable_mtls: {}",
        p("ca.pem"),
        cert.is_some()
    );
    if let Some(c) = cert {
        for side in ["listen", "connect"] {
            tls.push_str(&format!(
                ", {side}_certificate: {}, {side}_private_key: {}",
                p(&format!("{c}.pem")),
                p(&format!("{c}.key"))
            ));
        }
    }
    let text = format!(
        "{{ mode: \"peer\", listen: {{ endpoints: {} }}, connect: {{ endpoints: {} }}, scouting: {{ multicast: {{ enabled: false }}, gossip: {{ enabled: false }} }}, transport: {{ link: {{ protocols: [\"tls\"], tls: {{ {tls} }} }} }} }}\n",
        serde_json::to_string(listen).unwrap(),
        serde_json::to_string(connect).unwrap(),
    );
    let path = dir.join(file);
    std::fs::write(&path, text).unwrap();
    path
}

struct Killed(Child);

impl Drop for Killed {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

fn remote_status(cfg: &Path, pair: &str, timeout: &str) -> (bool, serde_json::Value, String) {
    let o = Command::new(BRIDGE)
        .args(["ctl", "--json", "--timeout", timeout, "--zenoh-config"])
        .arg(cfg)
        .args([pair, "status"])
        .output()
        .unwrap();
    let v = serde_json::from_str(String::from_utf8_lossy(&o.stdout).trim()).unwrap_or_default();
    (
        o.status.success(),
        v,
        String::from_utf8_lossy(&o.stderr).to_string(),
    )
}

#[test]
fn over_mutual_tls_the_bridge_serves_ctl_to_a_certified_client_only() {
    let dir = std::env::temp_dir().join(format!("robotctl-bridge-tls-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    make_pki(&dir, &["bridge", "client"]);
    let port = std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port();
    let endpoint = format!("tls/127.0.0.1:{port}");
    let bcfg = tls_config(
        &dir,
        "bridge.json5",
        std::slice::from_ref(&endpoint),
        &[],
        Some("bridge"),
    );
    let ccfg = tls_config(
        &dir,
        "client.json5",
        &[],
        std::slice::from_ref(&endpoint),
        Some("client"),
    );
    let anon = tls_config(
        &dir,
        "anonymous.json5",
        &[],
        std::slice::from_ref(&endpoint),
        None,
    );
    // No socket directory of pairs: the bridge serves none, and says so per request.
    let xdg = dir.join("xdg");
    std::fs::create_dir_all(&xdg).unwrap();
    let host = format!("tls-{}", std::process::id());
    let bridge = Killed(
        Command::new(BRIDGE)
            .env("XDG_RUNTIME_DIR", &xdg)
            .args(["serve", "--host", &host, "--zenoh-config"])
            .arg(&bcfg)
            .stdout(Stdio::null())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap(),
    );
    let pair = format!("{host}/nobody");
    // The certified client reaches the ctl queryable (retried while the bridge starts).
    let t0 = Instant::now();
    let reply = loop {
        let (_, v, stderr) = remote_status(&ccfg, &pair, "3s");
        if v.is_object() {
            break v;
        }
        assert!(
            t0.elapsed() < Duration::from_secs(60),
            "the certified client never reached the bridge: {stderr}"
        );
    };
    assert_eq!(reply["ok"], false, "{reply}");
    assert_eq!(
        reply["error"]["code"], "no_such_pair",
        "served over mutual TLS: {reply}"
    );
    // Without a client certificate the handshake fails: no bridge is found.
    let (ok, v, stderr) = remote_status(&anon, &pair, "2s");
    assert!(!ok && v.is_null(), "{v}");
    assert!(stderr.contains("no bridge serves"), "{stderr}");
    drop(bridge);
    let _ = std::fs::remove_dir_all(&dir);
}
