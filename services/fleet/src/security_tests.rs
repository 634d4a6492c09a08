//! The access-control table row by row (issue 29): what each service's certificate may do on
//! which key, evaluated the way zenoh does (a rule allows a message if its flow, message kind
//! and one of its key expressions match; default deny).

use crate::security::access_control;
use serde_json::Value;

/// Whether `pattern` (a zenoh key expression with `*` and `**`) includes `key` (itself possibly
/// a wildcard: zenoh allows a message when a rule's key expression includes the message's).
fn matches(pattern: &[&str], key: &[&str]) -> bool {
    match (pattern.first(), key.first()) {
        (None, None) => true,
        (Some(&"**"), _) => matches(&pattern[1..], key) || (!key.is_empty() && matches(pattern, &key[1..])),
        // A `*` includes any one chunk but not a `**`.
        (Some(&p), Some(&k)) => ((p == "*" && k != "**") || p == k) && matches(&pattern[1..], &key[1..]),
        _ => false,
    }
}

struct Table(Value);

impl Table {
    fn of() -> Self {
        let names = ["aggregator", "trainer-t1", "ranger-r1", "ranger-r2", "client", "router"].map(String::from);
        Self(access_control("f", &names))
    }

    /// May the service with certificate `name` send (`ingress`) or be sent (`egress`) `message`
    /// on `key` (under `omnirange/f/` unless it starts with `@`)?
    fn allows(&self, name: &str, flow: &str, message: &str, key: &str) -> bool {
        let key = format!("omnirange/f/{key}");
        let key: Vec<&str> = key.split('/').collect();
        let subject = self.0["subjects"]
            .as_array()
            .and_then(|s| s.iter().find(|s| s["cert_common_names"][0] == name))
            .map(|s| s["id"].clone())
            .unwrap_or_else(|| panic!("no subject {name}"));
        let policies = self.0["policies"].as_array().expect("policies");
        let rule_ids: Vec<&Value> = policies
            .iter()
            .filter(|p| p["subjects"].as_array().is_some_and(|s| s.contains(&subject)))
            .flat_map(|p| p["rules"].as_array().into_iter().flatten())
            .collect();
        let rules = self.0["rules"].as_array().expect("rules");
        rules.iter().filter(|r| rule_ids.contains(&&r["id"])).any(|r| {
            let has = |field: &str, v: &str| r[field].as_array().is_some_and(|a| a.iter().any(|x| x == v));
            has("flows", flow)
                && has("messages", message)
                && r["key_exprs"].as_array().is_some_and(|keys| {
                    keys.iter()
                        .filter_map(Value::as_str)
                        .any(|p| matches(&p.split('/').collect::<Vec<_>>(), &key))
                })
        })
    }
}

/// A cached publisher's heartbeat, cache queryable and token key under a scan key.
const ADV_PUB: &str = "@adv/pub/0123abcd/7/_";
/// A recovering subscriber's token key under a scan key.
const ADV_SUB: &str = "@adv/sub/0123abcd/9/_";

#[test]
fn each_service_writes_its_own_keys_only_and_its_advanced_keys_under_them() {
    let t = Table::of();
    let rows: [(&str, &str, &str, String, bool); 40] = [
        // A ranger: its own scans, their cache and heartbeats; nobody else's; no histogram.
        ("ranger-r1", "ingress", "put", "robot/r1/scan".into(), true),
        ("ranger-r1", "ingress", "put", format!("robot/r1/scan/{ADV_PUB}"), true),
        (
            "ranger-r1",
            "ingress",
            "declare_queryable",
            format!("robot/r1/scan/{ADV_PUB}"),
            true,
        ),
        (
            "ranger-r1",
            "ingress",
            "reply",
            format!("robot/r1/scan/{ADV_PUB}"),
            true,
        ),
        (
            "ranger-r1",
            "ingress",
            "liveliness_token",
            format!("robot/r1/scan/{ADV_PUB}"),
            true,
        ),
        ("ranger-r1", "egress", "query", format!("robot/r1/scan/{ADV_PUB}"), true),
        (
            "ranger-r1",
            "egress",
            "liveliness_token",
            format!("robot/r1/scan/{ADV_SUB}"),
            true,
        ),
        ("ranger-r1", "ingress", "put", "robot/r2/scan".into(), false),
        ("ranger-r1", "ingress", "put", format!("robot/r2/scan/{ADV_PUB}"), false),
        (
            "ranger-r1",
            "ingress",
            "declare_queryable",
            format!("robot/r2/scan/{ADV_PUB}"),
            false,
        ),
        ("ranger-r1", "ingress", "put", "histogram".into(), false),
        ("ranger-r1", "egress", "put", "histogram".into(), true),
        ("ranger-r1", "ingress", "liveliness_token", "alive/r1".into(), true),
        ("ranger-r1", "ingress", "liveliness_token", "alive/r2".into(), false),
        // The trainer: the model, the calibrations and its own laser scans.
        ("trainer-t1", "ingress", "put", "histogram".into(), true),
        ("trainer-t1", "ingress", "put", "calibration/cam_a".into(), true),
        ("trainer-t1", "ingress", "put", format!("robot/t1/scan/{ADV_PUB}"), true),
        ("trainer-t1", "ingress", "put", "robot/r1/scan".into(), false),
        // The aggregator reads every scan with its recovery, writes the map, writes no scan.
        (
            "aggregator",
            "ingress",
            "declare_subscriber",
            "robot/r1/scan".into(),
            true,
        ),
        (
            "aggregator",
            "ingress",
            "query",
            format!("robot/r1/scan/{ADV_PUB}"),
            true,
        ),
        (
            "aggregator",
            "ingress",
            "liveliness_token",
            format!("robot/r1/scan/{ADV_SUB}"),
            true,
        ),
        ("aggregator", "egress", "put", format!("robot/t1/scan/{ADV_PUB}"), true),
        ("aggregator", "ingress", "put", "robot/r1/scan".into(), false),
        // The recovering subscriber's wildcard queries and token, and the caches' replies
        // (a sample's own key), across both nodes of the link.
        ("aggregator", "ingress", "query", "robot/*/scan/@adv/**".into(), true),
        (
            "aggregator",
            "ingress",
            "query",
            "robot/*/scan/@adv/*/0123abcd/7/**".into(),
            true,
        ),
        (
            "aggregator",
            "ingress",
            "liveliness_token",
            "robot/*/scan/@adv/sub/0123abcd/9/_".into(),
            true,
        ),
        ("aggregator", "egress", "reply", "robot/r1/scan".into(), true),
        ("ranger-r1", "egress", "query", "robot/*/scan/@adv/**".into(), true),
        (
            "ranger-r1",
            "egress",
            "liveliness_token",
            "robot/*/scan/@adv/sub/0123abcd/9/_".into(),
            true,
        ),
        ("ranger-r1", "ingress", "reply", "robot/r1/scan".into(), true),
        ("ranger-r1", "ingress", "reply", "robot/r2/scan".into(), false),
        ("aggregator", "ingress", "put", "map/update".into(), true),
        // Pose corrections: the aggregator writes every robot's, a ranger takes only its own.
        ("aggregator", "ingress", "put", "robot/r2/pose".into(), true),
        ("ranger-r1", "ingress", "put", "robot/r1/pose".into(), false),
        ("ranger-r1", "egress", "put", "robot/r1/pose".into(), true),
        ("ranger-r1", "egress", "put", "robot/r2/pose".into(), false),
        // Map teaching: a ranger reads the map's updates and never writes them.
        ("ranger-r1", "egress", "put", "map/update".into(), true),
        ("ranger-r1", "ingress", "put", "map/update".into(), false),
        // An outside client reads and queries the map, writes nothing.
        ("client", "ingress", "put", "robot/r1/scan".into(), false),
        ("client", "ingress", "query", "map".into(), true),
    ];
    for (name, flow, message, key, allowed) in rows {
        assert_eq!(
            t.allows(name, flow, message, &key),
            allowed,
            "{name} {flow} {message} {key}"
        );
    }
}

#[test]
fn the_key_matcher_of_these_tests_follows_zenoh_wildcards() {
    let m = |p: &str, k: &str| matches(&p.split('/').collect::<Vec<_>>(), &k.split('/').collect::<Vec<_>>());
    assert!(m("a/*/c", "a/b/c"));
    assert!(!m("a/*/c", "a/b/x/c"));
    assert!(m("a/**", "a/b/x/c"));
    assert!(m("a/b/c/**", "a/b/c"), "** matches no chunk too");
    assert!(!m("a/b", "a/b/c"));
    assert!(
        m("a/*/c", "a/*/c") && !m("a/b/c", "a/*/c"),
        "a wildcard key is included only by a wildcard"
    );
    assert!(!m("a/*/c", "a/**/c"));
}
