//! The tuned gains of the reference policies: the one gains file,
//! `crates/gimbal-core/default_gains.toml`, compiled into the crate and parsed once.
//!
//! `benchmarks/tune.py` writes the file (never by hand); the core reads it for the PID
//! under a residual agent ([`crate::task::scenario::ResidualPid::default`]), and the Python
//! policies (`gimbal_gym.policies`) read the same text through the binding
//! (`gimbal_gym._core.DEFAULT_GAINS_TOML`), so every entry point gets the same numbers.
//!
//! Layout (docs/design.md section 2):
//!
//! ```toml
//! [pid]                      # the default gains of a policy, by parameter name
//! kp = 2.7
//! [tasks.sine-random.pid]    # a task's own gains: replace the default's, name by name
//! kp = 3.1
//! [results.pid]              # how they were chosen (the command that wrote them); not read
//! [tasks.sine-random.results.pid]
//! ```
//!
//! The policy tables are [`POLICY_TABLES`]; every other table is a record. Values here are
//! plain numbers by name: the control layer checks them when it builds a policy.

use std::collections::BTreeMap;
use std::sync::OnceLock;

use crate::error::{GimbalError, Result};

/// The text of the gains file, as compiled into the crate.
pub const DEFAULT_GAINS_TOML: &str = include_str!("../../default_gains.toml");

/// The policies whose default gains the file holds, by their command-line names.
pub const POLICY_TABLES: [&str; 4] = ["ppc", "pid", "adrc", "pid-ff"];

/// Parameter values by name.
pub type GainTable = BTreeMap<String, f64>;

/// The gains file, parsed: each policy's default table and each task's overrides.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Gains {
    defaults: BTreeMap<String, GainTable>,
    tasks: BTreeMap<String, BTreeMap<String, GainTable>>,
}

fn policy_tables(table: &toml::Table, context: &str) -> Result<BTreeMap<String, GainTable>> {
    let mut out = BTreeMap::new();
    for policy in POLICY_TABLES {
        let Some(value) = table.get(policy) else {
            continue;
        };
        let section = value.as_table().ok_or_else(|| {
            GimbalError::Scenario(format!("gains file: {context}{policy} must be a table"))
        })?;
        let mut gains = GainTable::new();
        for (name, v) in section {
            let number = v.as_float().or_else(|| v.as_integer().map(|i| i as f64));
            let number = number.filter(|x| x.is_finite()).ok_or_else(|| {
                GimbalError::Scenario(format!(
                    "gains file: {context}{policy}.{name} must be a finite number, got {v}"
                ))
            })?;
            gains.insert(name.clone(), number);
        }
        out.insert(policy.to_string(), gains);
    }
    Ok(out)
}

impl Gains {
    /// Parses the text of a gains file.
    ///
    /// # Errors
    /// [`GimbalError::Scenario`] for text that is not TOML, a policy table that is not a
    /// table of finite numbers, or a `tasks` entry that is not a table.
    pub fn parse(text: &str) -> Result<Self> {
        let table: toml::Table = text.parse().map_err(|e: toml::de::Error| {
            GimbalError::Scenario(format!("gains file: not valid TOML: {e}"))
        })?;
        let defaults = policy_tables(&table, "")?;
        let mut tasks = BTreeMap::new();
        if let Some(value) = table.get("tasks") {
            let all = value.as_table().ok_or_else(|| {
                GimbalError::Scenario("gains file: tasks must be a table of tasks".into())
            })?;
            for (task, value) in all {
                let own = value.as_table().ok_or_else(|| {
                    GimbalError::Scenario(format!("gains file: tasks.{task} must be a table"))
                })?;
                tasks.insert(task.clone(), policy_tables(own, &format!("tasks.{task}."))?);
            }
        }
        Ok(Self { defaults, tasks })
    }

    /// The gains of `policy` (a name of [`POLICY_TABLES`]) for `task`: the default table
    /// with the task's own entries replacing it name by name; the default alone for
    /// `None` or a task without its own table. Empty for a policy the file does not name
    /// (its hand-designed defaults then apply).
    pub fn policy(&self, policy: &str, task: Option<&str>) -> GainTable {
        let mut gains = self.defaults.get(policy).cloned().unwrap_or_default();
        if let Some(own) = task
            .and_then(|t| self.tasks.get(t))
            .and_then(|t| t.get(policy))
        {
            gains.extend(own.iter().map(|(k, v)| (k.clone(), *v)));
        }
        gains
    }

    /// The tasks with gains of their own, in name order.
    pub fn tasks(&self) -> impl Iterator<Item = &str> {
        self.tasks.keys().map(String::as_str)
    }
}

/// The compiled-in gains file, parsed at the first call.
pub fn tuned() -> &'static Gains {
    static TUNED: OnceLock<Gains> = OnceLock::new();
    // The text is a constant that `tests::the_shipped_file_parses` checks.
    TUNED.get_or_init(|| Gains::parse(DEFAULT_GAINS_TOML).expect("default_gains.toml parses"))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_shipped_file_parses_and_names_every_policy() {
        let gains = Gains::parse(DEFAULT_GAINS_TOML).unwrap();
        for policy in POLICY_TABLES {
            assert!(!gains.policy(policy, None).is_empty(), "{policy}");
        }
        assert_eq!(tuned(), &gains);
    }

    #[test]
    fn a_task_table_replaces_the_default_name_by_name() {
        let text = "[pid]\nkp = 1.0\nki = 2\n[tasks.fast.pid]\nkp = 5.0\n\
                    [results.pid]\ncommand = \"x\"\n[tasks.fast.results.pid]\nobjective = 1.0\n";
        let gains = Gains::parse(text).unwrap();
        let default = gains.policy("pid", None);
        assert_eq!(
            default,
            GainTable::from([("kp".into(), 1.0), ("ki".into(), 2.0)])
        );
        assert_eq!(gains.policy("pid", Some("other")), default);
        let fast = gains.policy("pid", Some("fast"));
        assert_eq!(
            fast,
            GainTable::from([("kp".into(), 5.0), ("ki".into(), 2.0)])
        );
        assert!(gains.policy("adrc", Some("fast")).is_empty());
        assert_eq!(gains.tasks().collect::<Vec<_>>(), ["fast"]);
    }

    #[test]
    fn bad_files_are_errors() {
        for text in [
            "[pid",
            "pid = 1.0",
            "[pid]\nkp = \"big\"",
            "[pid]\nkp = nan",
            "tasks = 3",
            "[tasks]\nfast = 1",
            "[tasks.fast]\npid = 2",
        ] {
            assert!(
                matches!(Gains::parse(text), Err(GimbalError::Scenario(_))),
                "{text}"
            );
        }
    }
}
