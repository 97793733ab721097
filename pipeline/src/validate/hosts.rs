//! `[hosts.NAME]` and each stage's `host`: where the stages of a pipeline placed on several
//! machines run, and how those machines' Zenoh sessions reach each other.

use std::ops::Range;

use toml::de::{DeTable, DeValue};

use super::{RawStage, Val, Validator, entries, quoted_list, valid_name};
use crate::diagnostics::{ProblemKind, suggestion};
use crate::model::Host;

/// The keys of a `[hosts.NAME]` table.
pub(super) const HOST_KEYS: &[&str] = &["listen", "connect", "zenoh"];

/// The Zenoh transports a sarex link is built with.
pub const LINK_PROTOCOLS: &[&str] = &["tcp"];

/// Zenoh configuration keys a host sets through its own keys, not through `[hosts.NAME.zenoh]`.
const OWN_ZENOH_KEYS: &[(&str, &str)] = &[("listen/endpoints", "listen"), ("connect/endpoints", "connect")];

/// Why `endpoint` is not a Zenoh endpoint a sarex link can use (`tcp/HOST:PORT`, optionally
/// followed by Zenoh's `?metadata` and `#configuration` parts); `None` when it is one.
pub fn endpoint_problem(endpoint: &str) -> Option<String> {
    let Some((protocol, rest)) = endpoint.split_once('/') else {
        return Some("an endpoint is `PROTOCOL/ADDRESS`, e.g. `tcp/127.0.0.1:7447`".into());
    };
    if !LINK_PROTOCOLS.contains(&protocol) {
        return Some(format!(
            "protocol `{protocol}`: sarex links hosts over {} (the Zenoh transport it is built with)",
            quoted_list(LINK_PROTOCOLS)
        ));
    }
    let address = rest.split(['?', '#']).next().unwrap_or("");
    if address.parse::<std::net::SocketAddr>().is_ok() {
        return None;
    }
    let Some((name, port)) = address.rsplit_once(':') else {
        return Some(format!("address `{address}` has no port: `HOST:PORT`"));
    };
    if port.parse::<u16>().is_err() {
        return Some(format!("port `{port}` is not a number from 0 to 65535"));
    }
    let label_ok = |label: &str| {
        !label.is_empty()
            && label.len() <= 63
            && label.chars().all(|c| c.is_ascii_alphanumeric() || c == '-')
            && !label.starts_with('-')
            && !label.ends_with('-')
    };
    if name.is_empty() || name.len() > 253 || !name.split('.').all(label_ok) {
        return Some(format!(
            "`{name}` is neither an IP address nor a host name (`[::1]:PORT` for IPv6)"
        ));
    }
    None
}

impl Validator {
    /// The `[hosts]` table: each host with where its table is.
    pub(super) fn hosts(&mut self, table: &DeTable<'_>) -> Vec<(Host, Range<usize>)> {
        let mut hosts = Vec::new();
        for (key, value) in entries(table) {
            let name = key.get_ref().as_ref();
            if !valid_name(name) {
                self.c.report(
                    ProblemKind::InvalidName,
                    key.span(),
                    format!("invalid host name `{name}`"),
                    "invalid name",
                    Some("use ASCII letters, digits, `_` and `-`: the name is part of Zenoh keys".into()),
                );
            }
            let place = format!("[hosts.{name}]");
            let Some(body) = self.table(key, value, "[hosts]") else {
                continue;
            };
            let mut host = Host {
                name: name.to_owned(),
                listen: Vec::new(),
                connect: Vec::new(),
                zenoh: Vec::new(),
            };
            for (key, value) in entries(body) {
                let k = key.get_ref().as_ref();
                match k {
                    "listen" => host.listen = self.endpoints(k, &place, value),
                    "connect" => host.connect = self.endpoints(k, &place, value),
                    "zenoh" => {
                        if let Some(table) = self.table(key, value, &place) {
                            host.zenoh = self.zenoh_keys(table, &format!("[hosts.{name}.zenoh]"));
                        }
                    }
                    _ => self.unknown_key(key, &place, HOST_KEYS),
                }
            }
            if self.complete && host.listen.is_empty() && host.connect.is_empty() && host.zenoh.is_empty() {
                self.c.report(
                    ProblemKind::MissingKey,
                    value.span(),
                    format!("{place} has no `listen` and no `connect` endpoint"),
                    "how do the other hosts reach this one?",
                    Some(
                        "e.g. `listen = [\"tcp/0.0.0.0:7447\"]`, or `connect = [\"tcp/OTHER:7447\"]`".into(),
                    ),
                );
            }
            hosts.push((host, key.span()));
        }
        hosts
    }

    /// A list of endpoints, each checked ([`endpoint_problem`]) where it is written.
    fn endpoints(&mut self, key: &str, place: &str, value: &Val<'_>) -> Vec<String> {
        let DeValue::Array(items) = value.get_ref() else {
            self.wrong_type(key, place, value, "array of endpoint strings");
            return Vec::new();
        };
        let mut out = Vec::new();
        for item in items {
            let Some(text) = self.string(key, place, item) else {
                continue;
            };
            match endpoint_problem(text) {
                None => out.push(text.to_owned()),
                Some(why) => self.c.report(
                    ProblemKind::BadEndpoint,
                    item.span(),
                    format!("endpoint `{text}` in `{key}` of {place} does not parse"),
                    "not an endpoint",
                    Some(why),
                ),
            }
        }
        out
    }

    /// `[hosts.NAME.zenoh]`: Zenoh configuration paths with their values, as JSON.
    fn zenoh_keys(&mut self, table: &DeTable<'_>, place: &str) -> Vec<(String, serde_json::Value)> {
        let mut out = Vec::new();
        for (key, value) in entries(table) {
            let path = key.get_ref().as_ref();
            let shape_ok = !path.is_empty()
                && path.split('/').all(|part| {
                    !part.is_empty() && part.chars().all(|c| c.is_ascii_alphanumeric() || c == '_')
                });
            if let Some((_, own)) = OWN_ZENOH_KEYS.iter().find(|(zenoh, _)| *zenoh == path) {
                self.c.report(
                    ProblemKind::InvalidValue,
                    key.span(),
                    format!("`{path}` in {place}: give it as the host's `{own}`"),
                    "set by the host's own key",
                    None,
                );
                continue;
            }
            if !shape_ok {
                self.c.report(
                    ProblemKind::InvalidValue,
                    key.span(),
                    format!("`{path}` in {place} is not a Zenoh configuration path"),
                    "not a path",
                    Some("a path of Zenoh's configuration, e.g. \"transport/link/tx/lease\" = 2000".into()),
                );
                continue;
            }
            if let Some(value) = self.convert(value).and_then(|v| serde_json::to_value(v).ok()) {
                out.push((path.to_owned(), value));
            }
        }
        out
    }

    /// Every stage on a declared host, and every declared host with a stage.
    pub(super) fn placement(&mut self, stages: &[RawStage], hosts: &[(Host, Range<usize>)]) {
        let names: Vec<&str> = hosts.iter().map(|(h, _)| h.name.as_str()).collect();
        for stage in stages {
            match &stage.host {
                Some((host, span)) if !names.contains(&host.as_str()) => {
                    let hint = if names.is_empty() {
                        Some(format!(
                            "declare it as a [hosts.{host}] table with its Zenoh endpoints"
                        ))
                    } else {
                        suggestion(host, names.iter().copied())
                            .or_else(|| Some(format!("declared hosts: {}", quoted_list(&names))))
                    };
                    self.c.report(
                        ProblemKind::UnknownHost,
                        span.clone(),
                        format!(
                            "stage `{}` is placed on host `{host}`, which [hosts] does not declare",
                            stage.name
                        ),
                        "unknown host",
                        hint,
                    );
                }
                None if !names.is_empty() => self.c.report(
                    ProblemKind::MissingKey,
                    stage.table_span.clone(),
                    format!(
                        "missing `host` in [stages.{}]: the file places its stages on hosts {}",
                        stage.name,
                        quoted_list(&names)
                    ),
                    "this stage needs `host = \"...\"`",
                    None,
                ),
                _ => {}
            }
        }
        for (host, span) in hosts {
            if !stages
                .iter()
                .any(|s| s.host.as_ref().is_some_and(|(h, _)| *h == host.name))
            {
                self.c.report(
                    ProblemKind::UnknownHost,
                    span.clone(),
                    format!("host `{}` runs no stage", host.name),
                    "no stage has `host = \"...\"` naming it",
                    Some("remove the table, or place a stage on it".into()),
                );
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::endpoint_problem;

    #[test]
    fn endpoints_are_tcp_with_an_address_and_a_port() {
        for ok in [
            "tcp/127.0.0.1:7447",
            "tcp/[::1]:7447",
            "tcp/robot.local:7447",
            "tcp/0.0.0.0:0",
            "tcp/10.0.0.2:7447#iface=eth0",
            "tcp/host-1:7447?prio=1",
        ] {
            assert_eq!(endpoint_problem(ok), None, "{ok}");
        }
        for (bad, why) in [
            ("127.0.0.1:7447", "PROTOCOL/ADDRESS"),
            ("udp/127.0.0.1:7447", "protocol `udp`"),
            ("tcp/127.0.0.1", "no port"),
            ("tcp/127.0.0.1:70000", "port `70000`"),
            ("tcp/127.0.0.1:x", "port `x`"),
            ("tcp/:7447", "neither an IP address"),
            ("tcp/bad_name:7447", "neither an IP address"),
            ("tcp/-a.b:7447", "neither an IP address"),
        ] {
            let problem = endpoint_problem(bad).unwrap_or_else(|| panic!("{bad} accepted"));
            assert!(problem.contains(why), "{bad}: {problem}");
        }
    }
}
