//! The run's iceoryx2 prefix: choosing it, the config that uses it, and removing what was left
//! under it (this run's files after it stops; earlier runs' whose launcher died).

use std::collections::BTreeSet;
use std::path::{Path, PathBuf};
use std::sync::Mutex;
use std::time::{SystemTime, UNIX_EPOCH};

use iceoryx2::config::Config;
use iceoryx2::prelude::{CallbackProgression, FileName, Node, NodeState, SemanticString, ipc};

use super::LaunchError;

/// Every run prefix starts with this: `sx{launcher pid}_{n}_`.
pub const PREFIX_HEAD: &str = "sx";
pub use sarex_stage_runtime::SHM_DIR;

/// A new iceoryx2 prefix for a run, `sx{pid}_{n}_` with `n` in 0..10⁶ taken from the clock;
/// distinct from every other prefix this process chose, and short, since it starts every
/// shared-memory and iceoryx2 file name of the run.
pub fn unique_prefix() -> String {
    static USED: Mutex<BTreeSet<u32>> = Mutex::new(BTreeSet::new());
    let nanos = SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map_or(0, |d| d.subsec_nanos());
    let mut n = nanos % 1_000_000;
    let mut used = USED.lock().unwrap_or_else(|poisoned| poisoned.into_inner());
    while !used.insert(n) {
        n = (n + 1) % 1_000_000;
    }
    format!("{PREFIX_HEAD}{}_{n}_", std::process::id())
}

/// The launcher pid and the whole prefix, if `name` (a file name) starts with a run prefix.
pub fn parse_prefix(name: &str) -> Option<(u32, String)> {
    let rest = name.strip_prefix(PREFIX_HEAD)?;
    let (pid, rest) = rest.split_once('_')?;
    let (n, _) = rest.split_once('_')?;
    let digits = |s: &str| !s.is_empty() && s.len() <= 10 && s.chars().all(|c| c.is_ascii_digit());
    if !digits(pid) || !digits(n) {
        return None;
    }
    Some((pid.parse().ok()?, format!("{PREFIX_HEAD}{pid}_{n}_")))
}

/// The iceoryx2 config of a run: the default config with the run's prefix. Stages and the
/// launcher use it, so one run's services and files never meet another's.
pub fn iceoryx_config(prefix: &str) -> Result<Config, LaunchError> {
    let mut config = Config::default();
    config.global.prefix = FileName::new(prefix.as_bytes()).map_err(|e| LaunchError::Prefix {
        prefix: prefix.to_owned(),
        reason: format!("{e:?}"),
    })?;
    Ok(config)
}

use sarex_stage_runtime::{iceoryx_root, walk};
pub use sarex_stage_runtime::{prefixed_entries, remove_prefixed_entries};

/// What [`clean_stale_resources`] did.
#[derive(Debug, Clone, Default)]
pub struct StaleCleanup {
    /// Dead iceoryx2 nodes whose resources were removed.
    pub dead_nodes: u64,
    /// Dead nodes that could not be cleaned (permissions, another cleaner).
    pub failed: u64,
    /// Prefixes of earlier runs whose launcher is dead and that had no live node.
    pub stale_prefixes: Vec<String>,
    /// Files and directories removed for those prefixes.
    pub removed: Vec<PathBuf>,
}

/// Removes the iceoryx2 resources of dead processes: the dead nodes of the default config,
/// and everything under the prefix of an earlier run whose launcher process is gone (after
/// cleaning that prefix's dead nodes; a prefix that still has a live node is left alone).
pub fn clean_stale_resources() -> StaleCleanup {
    let mut report = StaleCleanup::default();
    clean_dead_nodes(&Config::default(), &mut report);
    let mut prefixes = BTreeSet::new();
    for dir in [PathBuf::from(SHM_DIR), iceoryx_root()] {
        walk(&dir, &mut |path| {
            if let Some(name) = path.file_name().and_then(|n| n.to_str())
                && let Some((pid, prefix)) = parse_prefix(name)
                && !process_exists(pid)
            {
                prefixes.insert(prefix);
            }
        });
    }
    for prefix in prefixes {
        let Ok(config) = iceoryx_config(&prefix) else {
            continue;
        };
        if clean_dead_nodes(&config, &mut report) {
            continue; // someone still uses it
        }
        report.removed.extend(remove_prefixed_entries(&prefix));
        report.stale_prefixes.push(prefix);
    }
    report
}

/// Cleans the dead nodes under `config`; returns whether a live node was seen.
fn clean_dead_nodes(config: &Config, report: &mut StaleCleanup) -> bool {
    let mut alive = false;
    let _ = Node::<ipc::Service>::list(config, |state| {
        match state {
            NodeState::Dead(view) => match view.try_remove_stale_resources() {
                Ok(()) => report.dead_nodes += 1,
                Err(_) => report.failed += 1,
            },
            NodeState::Alive(_) => alive = true,
            NodeState::Inaccessible(_) | NodeState::Undefined(_) => {}
        }
        CallbackProgression::Continue
    });
    alive
}

/// Whether a process with this pid exists (possibly as a zombie).
pub(crate) fn process_exists(pid: u32) -> bool {
    Path::new("/proc").join(pid.to_string()).exists()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn prefixes_are_distinct_and_parse_back() {
        let prefixes: BTreeSet<String> = (0..200).map(|_| unique_prefix()).collect();
        assert_eq!(prefixes.len(), 200);
        for prefix in &prefixes {
            let (pid, parsed) = parse_prefix(&format!("{prefix}abc.dynamic")).unwrap();
            assert_eq!(pid, std::process::id());
            assert_eq!(&parsed, prefix);
            assert!(prefix.len() <= 2 + 10 + 1 + 6 + 1);
        }
    }

    #[test]
    fn other_names_are_not_run_prefixes() {
        for name in ["iox2_abc", "sx_1_", "sx12_", "sx12_ab_", "sxa_1_x", "sx1_2"] {
            assert_eq!(parse_prefix(name), None, "{name}");
        }
        assert_eq!(
            parse_prefix("sx12_34_node.details"),
            Some((12, "sx12_34_".into()))
        );
    }

    #[test]
    fn the_config_carries_the_prefix() {
        let config = iceoryx_config("sx1_2_").unwrap();
        assert_eq!(config.global.prefix.to_string(), "sx1_2_");
        assert!(iceoryx_config("a/b").is_err());
    }
}
