//! Who may join a fleet and what each may do (issue 13): a fleet CA and one certificate per
//! service (zenoh over TLS with mutual authentication: a process without a certificate signed
//! by the CA cannot connect at all), and zenoh access control with default deny, naming each
//! service by its certificate's common name.
//!
//! Every node enforces the same policy on its links to the others. On node X, for a remote
//! service S: S may *write* a key (X takes its puts, and tells S where X subscribes), *read* it
//! (X sends S the puts, and takes S's subscriptions), *serve* it (a queryable: X sends S queries
//! and takes its replies) or *query* it. The roles:
//!
//! | service | writes | serves | reads / queries |
//! |---|---|---|---|
//! | `trainer-<id>` | `histogram`, `calibration/**`, `robot/<id>/scan` | `histogram`, `calibration/**` | — |
//! | `ranger-<id>` | `robot/<id>/scan` | — | `histogram`, `calibration/**`, `robot/<id>/pose`, `map/update` |
//! | `aggregator` | `map/update`, `map/changes`, `robot/*/pose` | `map` | `robot/*/scan` |
//! | `client`, `observer` (outside clients; `omnirange record`) | — | — | `robot/*/scan`, `robot/*/pose`, `map/update`, `map/changes`, `histogram`, `calibration/**`, queries `map` |
//!
//! (keys under `omnirange/<fleet>/`). A node tells a writer about all its subscriptions (they
//! are often wildcards, and reveal no data). Every fleet service also holds its liveliness token
//! `alive/<id>`, may watch `alive/*`, and may use zenoh-ext's advanced keys under its own write
//! and read keys (`<key>/@adv/pub/**`, `<key>/@adv/sub/**`: the scan caches, heartbeats and
//! their liveliness; see `advanced_rules`).

use serde_json::{Value, json};

/// Every message kind zenoh's access control knows.
const ALL_MESSAGES: [&str; 9] = [
    "put",
    "delete",
    "declare_subscriber",
    "query",
    "declare_queryable",
    "reply",
    "liveliness_token",
    "declare_liveliness_subscriber",
    "liveliness_query",
];

/// The name of the observer certificate `omnirange certs` also writes (for outside clients).
pub const CLIENT: &str = "client";

/// The certificate of `omnirange record` (the `observer` child of `run --record/--foxglove`):
/// the client's read-only grants under its own name.
pub const OBSERVER: &str = "observer";

/// The services of a fleet, by the names their certificates carry.
pub fn service_names(config: &config::Config) -> Vec<String> {
    let mut names = vec!["aggregator".to_owned()];
    names.extend(config.robots.iter().map(|r| crate::robot_service(r.role, &r.id)));
    names.push(CLIENT.to_owned());
    names.push(OBSERVER.to_owned());
    names.push(ROUTER.to_owned());
    names
}

/// The base station's router certificate: across hosts every service's traffic comes through
/// it, so the router is where the per-service rules apply, and the services allow the router.
pub const ROUTER: &str = "router";

/// What one service may do, as key expressions (already under `omnirange/<fleet>/`).
#[derive(Default)]
struct Grants {
    writes: Vec<String>,
    serves: Vec<String>,
    reads: Vec<String>,
    queries: Vec<String>,
    fleet_member: bool,
    token: Option<String>,
}

fn grants_of(name: &str, fleet: &str) -> Grants {
    let k = |s: &str| format!("omnirange/{fleet}/{s}");
    let robot = |prefix: &str| name.strip_prefix(prefix).map(str::to_owned);
    if let Some(id) = robot("trainer-") {
        Grants {
            writes: vec![k("histogram"), k("calibration/**"), k(&format!("robot/{id}/scan"))],
            serves: vec![k("histogram"), k("calibration/**")],
            fleet_member: true,
            token: Some(k(&format!("alive/{id}"))),
            ..Grants::default()
        }
    } else if let Some(id) = robot("ranger-") {
        Grants {
            writes: vec![k(&format!("robot/{id}/scan"))],
            reads: vec![
                k("histogram"),
                k("calibration/**"),
                k(&format!("robot/{id}/pose")),
                k("map/update"),
            ],
            queries: vec![k("histogram"), k("calibration/**")],
            fleet_member: true,
            token: Some(k(&format!("alive/{id}"))),
            ..Grants::default()
        }
    } else if name == "aggregator" {
        Grants {
            writes: vec![k("map/update"), k("map/changes"), k("robot/*/pose")],
            serves: vec![k("map")],
            reads: vec![k("robot/*/scan")],
            fleet_member: true,
            token: Some(k("alive/aggregator")),
            ..Grants::default()
        }
    } else {
        Grants {
            reads: vec![
                k("robot/*/scan"),
                k("robot/*/pose"),
                k("map/update"),
                k("map/changes"),
                k("histogram"),
                k("calibration/**"),
            ],
            queries: vec![k("map")],
            ..Grants::default()
        }
    }
}

/// zenoh-ext's advanced pub/sub keys sit *after* the key they serve: a cached publisher of `K`
/// puts heartbeats on, serves its cache on and holds a liveliness token on `K/@adv/pub/…`; a
/// recovering subscriber of `S` (a wildcard, `robot/*/scan`) holds its token on `S/@adv/sub/…`,
/// watches `S/@adv/pub/**` and queries `S/@adv/**` (history) and `S/@adv/*/<zid>/<eid>/**`
/// (retransmission); a cache replies with each sample's own key, `K` (zenoh-ext 1.10,
/// `advanced_publisher.rs`, `advanced_subscriber.rs`, `advanced_cache.rs`). zenoh allows a
/// message when a rule's key expression *includes* its key (`nodes_including`), so wildcard
/// queries and tokens need rules that include them. A blanket `@adv/**` matches none of these
/// (issue 29: under `--secure` every cache query and heartbeat was denied, and a restarted
/// aggregator lost 52 scans). Writers put and serve only under their own write keys; readers
/// query and watch only under their read keys. What a writer may be *sent* under any advanced
/// key of the fleet (a query, a subscriber's token) reveals nothing: it answers for its own
/// cache only.
fn advanced_rules(fleet: &str, g: &Grants, rule: &mut impl FnMut(&[&str], &[&str], &[String])) {
    let under = |keys: &[String], part: &str| keys.iter().map(|k| format!("{k}/@adv/{part}")).collect::<Vec<_>>();
    let (writes_pub, writes_sub) = (under(&g.writes, "pub/**"), under(&g.writes, "sub/**"));
    rule(
        &["ingress"],
        &["put", "declare_queryable", "reply", "liveliness_token"],
        &writes_pub,
    );
    rule(&["ingress"], &["reply"], &g.writes);
    rule(
        &["ingress"],
        &["declare_liveliness_subscriber", "liveliness_query"],
        &writes_sub,
    );
    if !g.writes.is_empty() {
        let any_adv = format!("omnirange/{fleet}/**/@adv/**");
        rule(&["egress"], &["query", "liveliness_token", "reply"], &[any_adv]);
    }
    let (reads_pub, reads_sub, reads_all) = (
        under(&g.reads, "pub/**"),
        under(&g.reads, "sub/**"),
        under(&g.reads, "**"),
    );
    rule(
        &["egress"],
        &["put", "declare_queryable", "reply", "liveliness_token"],
        &reads_pub,
    );
    rule(&["egress"], &["reply"], &g.reads);
    rule(&["ingress"], &["query"], &reads_all);
    rule(
        &["ingress"],
        &[
            "declare_subscriber",
            "declare_liveliness_subscriber",
            "liveliness_query",
        ],
        &reads_pub,
    );
    rule(&["ingress"], &["liveliness_token"], &reads_sub);
}

/// zenoh's `access_control` section for a fleet of these services: default deny; per service
/// the rules of the module doc.
pub fn access_control(fleet: &str, names: &[String]) -> Value {
    let mut rules = Vec::new();
    let mut subjects = Vec::new();
    let mut policies = Vec::new();
    for (n, name) in names.iter().enumerate() {
        let g = grants_of(name, fleet);
        let mut ids = Vec::new();
        let mut rule = |flows: &[&str], messages: &[&str], keys: &[String]| {
            if keys.is_empty() {
                return;
            }
            let id = format!("s{n}_r{}", ids.len());
            rules.push(
                json!({"id": id, "permission": "allow", "flows": flows, "messages": messages, "key_exprs": keys}),
            );
            ids.push(id);
        };
        rule(&["ingress"], &["put", "delete"], &g.writes);
        // Telling S where this node subscribes leaks no data, and a subscription is often a
        // wildcard (`robot/*/scan`) that no single write key contains.
        if !g.writes.is_empty() {
            rule(&["egress"], &["declare_subscriber"], &[format!("omnirange/{fleet}/**")]);
        }
        rule(&["ingress"], &["declare_queryable", "reply"], &g.serves);
        rule(&["egress"], &["query"], &g.serves);
        rule(&["egress"], &["put", "delete"], &g.reads);
        rule(&["ingress"], &["declare_subscriber"], &g.reads);
        rule(&["ingress"], &["query"], &g.queries);
        rule(&["egress"], &["declare_queryable", "reply"], &g.queries);
        if let Some(token) = &g.token {
            rule(&["ingress"], &["liveliness_token"], std::slice::from_ref(token));
        }
        if name == ROUTER {
            rule(&["ingress", "egress"], &ALL_MESSAGES, &["**".to_owned()]);
        }
        if g.fleet_member {
            let alive = vec![format!("omnirange/{fleet}/alive/*")];
            rule(&["egress"], &["liveliness_token"], &alive);
            rule(
                &["ingress"],
                &["declare_liveliness_subscriber", "liveliness_query"],
                &alive,
            );
            rule(&["egress"], &["reply"], &alive);
        }
        advanced_rules(fleet, &g, &mut rule);
        let subject = format!("s{n}");
        subjects.push(json!({"id": subject, "cert_common_names": [name]}));
        policies.push(json!({"id": format!("p{n}"), "rules": ids, "subjects": [subject]}));
    }
    json!({
        "enabled": true,
        "default_permission": "deny",
        "rules": rules,
        "subjects": subjects,
        "policies": policies,
    })
}
