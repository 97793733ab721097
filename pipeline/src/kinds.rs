//! The built-in stage kinds: the registry `sarex check` and the launcher read. Each kind's
//! contract — its typed ports and its parameters — is declared once, in its stage's crate
//! (`stages/*/src/kind.rs`, a [`KindSpec`]); this module only lists them.

pub use sarex_stage_runtime::kind::{
    FloatRange, KindInput, KindOutput, KindSpec, ParamSpec, ParamType, STATS_OUTPUT,
};

/// `sarex/StageStats/v2`, the payload of every stage's implicit [`STATS_OUTPUT`].
pub const STAGE_STATS: &str = sarex_ipc_types::type_names::STAGE_STATS;

/// `sarex/ActionCommand/v1`, what a lockstep sensor waits for.
pub const ACTION_COMMAND: &str = sarex_ipc_types::type_names::ACTION_COMMAND;

/// The kind of the pipeline's source: the first stage of this kind ends the episode when it
/// exits with status 0.
pub const SOURCE_KIND: &str = sarex_sensor_bridge::kind::NAME;

/// Every built-in kind, in pipeline order.
pub const KINDS: &[KindSpec] = &[
    sarex_sensor_bridge::kind::KIND,
    sarex_seg_adapter::kind::KIND,
    sarex_semantic_stage::kind::KIND,
    sarex_valuemap_stage::kind::KIND,
    sarex_policy_stage::kind::KIND,
];

/// The built-in kind called `name`.
pub fn kind(name: &str) -> Option<&'static KindSpec> {
    KINDS.iter().find(|k| k.name == name)
}

/// The table of the built-in kinds' ports, as the crate docs show it: one row per kind,
/// inputs (optional ones in parentheses) and outputs, in Markdown.
pub fn ports_table() -> String {
    let mut table =
        String::from("| kind | inputs (optional ones in parentheses) | outputs |\n|---|---|---|\n");
    for kind in KINDS {
        let inputs: Vec<String> = kind
            .inputs
            .iter()
            .map(|i| match i.required {
                true => format!("`{}`", i.name),
                false => format!("(`{}`)", i.name),
            })
            .collect();
        let outputs: Vec<String> = kind.outputs.iter().map(|o| format!("`{}`", o.name)).collect();
        table += &format!(
            "| `{}` | {} | {} |\n",
            kind.name,
            inputs.join(", "),
            outputs.join(", ")
        );
    }
    table
}

/// Whether `name` looks like a payload type name: `owner/Name/vN` (three non-empty parts
/// without spaces, the last `v` and digits).
pub fn is_type_name(name: &str) -> bool {
    let parts: Vec<&str> = name.split('/').collect();
    let [owner, ty, version] = parts.as_slice() else {
        return false;
    };
    let clean = |s: &str| !s.is_empty() && !s.chars().any(char::is_whitespace);
    clean(owner)
        && clean(ty)
        && version
            .strip_prefix('v')
            .is_some_and(|d| !d.is_empty() && d.chars().all(|c| c.is_ascii_digit()))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_port_carries_a_payload_type_of_ipc_types() {
        let mut names: Vec<&str> = vec![STAGE_STATS];
        for kind in KINDS {
            names.extend(kind.inputs.iter().map(|i| i.type_name));
            names.extend(kind.outputs.iter().map(|o| o.type_name));
        }
        for name in names {
            assert!(
                sarex_ipc_types::type_names::ALL.contains(&name),
                "{name} is not a type name in sarex-ipc-types"
            );
        }
    }

    #[test]
    fn every_required_unless_names_real_params() {
        for kind in KINDS {
            for (required, other, values) in kind.required_unless {
                assert!(kind.param(required).is_some());
                match kind.param(other).map(|p| p.ty) {
                    Some(ParamType::Enum(allowed)) => assert!(values.iter().all(|v| allowed.contains(v))),
                    other => panic!("{}: {other:?}", kind.name),
                }
            }
        }
    }

    /// The crate docs' table of ports is the registry's, row for row.
    #[test]
    fn the_documented_ports_are_the_declared_ones() {
        let docs: String = include_str!("lib.rs")
            .lines()
            .filter_map(|l| l.strip_prefix("//! "))
            .filter(|l| l.starts_with('|'))
            .map(|l| format!("{l}\n"))
            .collect();
        assert_eq!(
            docs,
            ports_table(),
            "pipeline/src/lib.rs's table: update it to this"
        );
    }

    #[test]
    fn type_name_shape() {
        assert!(is_type_name("sarex/DepthFrame/v1"));
        assert!(is_type_name("lab/MyThing/v12"));
        assert!(!is_type_name("sarex/DepthFrame"));
        assert!(!is_type_name("sarex/Depth Frame/v1"));
        assert!(!is_type_name("sarex/DepthFrame/1"));
        assert!(!is_type_name("a/b/v"));
    }
}
