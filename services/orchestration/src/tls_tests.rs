//! zenoh over TLS with the fleet's certificates (issue 29): a certificate of the fleet's CA
//! links, one from another CA does not, whatever its name.

use std::path::Path;
use std::time::{Duration, Instant};
use transport::{Security, ZenohConfig};

fn secure(dir: &Path, name: &str, listen: Vec<String>, connect: Vec<String>) -> ZenohConfig {
    ZenohConfig {
        mode: "peer".into(),
        listen,
        connect,
        security: Some(Security {
            ca_pem: dir.join("ca.pem"),
            cert_pem: dir.join(format!("{name}.pem")),
            key_pem: dir.join(format!("{name}.key")),
            access_control_json: None,
        }),
    }
}

/// Whether `session` has a peer within `wait` (polled).
fn links_within(session: &transport::Session, rt: &tokio::runtime::Runtime, wait: Duration) -> bool {
    let started = Instant::now();
    while started.elapsed() < wait {
        if rt.block_on(session.peers()) > 0 {
            return true;
        }
        std::thread::sleep(Duration::from_millis(50));
    }
    false
}

#[test]
fn a_certificate_from_another_ca_is_refused_and_one_of_the_fleets_links() {
    let base = std::env::temp_dir().join(format!("omr-tls-{}-{}", std::process::id(), fleet::now_ns()));
    let names = ["aggregator".to_owned(), "ranger-r1".to_owned()];
    let (fleet, stranger) = (base.join("fleet"), base.join("stranger"));
    crate::certs::write_flat(&fleet, &names, 2).expect("the fleet's certificates");
    crate::certs::write_flat(&stranger, &names, 2).expect("another CA's");
    let rt = fleet::service_runtime().expect("runtime");
    let listen = vec!["tls/127.0.0.1:0".to_owned()];
    let (server, endpoints) = rt
        .block_on(transport::open_session_listening(&secure(
            &fleet,
            "aggregator",
            listen,
            vec![],
        )))
        .expect("listening session");
    // Same name, other CA: the handshake fails on both sides, no link.
    let intruder = rt
        .block_on(transport::open_session(&secure(
            &stranger,
            "ranger-r1",
            vec![],
            endpoints.clone(),
        )))
        .expect("a peer opens while it retries");
    assert!(
        !links_within(&intruder, &rt, Duration::from_secs(3)),
        "a certificate of another CA linked"
    );
    // The positive control: the fleet's own certificate links.
    let member = rt
        .block_on(transport::open_session(&secure(&fleet, "ranger-r1", vec![], endpoints)))
        .expect("member");
    assert!(
        links_within(&member, &rt, Duration::from_secs(20)),
        "the fleet's certificate did not link"
    );
    assert!(
        !links_within(&intruder, &rt, Duration::from_millis(200)),
        "still no link for the intruder"
    );
    for s in [intruder, member, server] {
        let _ = rt.block_on(transport::close(&s));
    }
    let _ = std::fs::remove_dir_all(&base);
}
