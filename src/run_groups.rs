//! Runs told apart by their configs: a run's identity is its full `config.toml` (plus the
//! environment), flattened to dotted keys; runs that differ only in their seed form one
//! group, and groups are named by the keys whose values differ between them. `plot runs`
//! draws one curve per group; `report` splits a table column whose runs differ in any key.

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};
use successrl_deep::config::Config;

/// Dotted key (`agent.learning_rate`) → its value as TOML writes it (strings bare).
pub type Flat = BTreeMap<String, String>;

/// Every key of `config`, nested tables flattened (`agent.actor.width`); a key left
/// unset (an absent `Option`) is missing from the map.
pub fn flatten(config: &Config) -> Flat {
    let mut flat = Flat::new();
    // A Config always serialises: every field is a plain TOML value.
    if let Ok(table) = toml::Table::try_from(config) {
        flatten_into("", &table, &mut flat);
    }
    flat
}

fn flatten_into(prefix: &str, table: &toml::Table, out: &mut Flat) {
    for (key, value) in table {
        let key = format!("{prefix}{key}");
        match value {
            toml::Value::Table(t) => flatten_into(&format!("{key}."), t, out),
            toml::Value::String(s) => {
                out.insert(key, s.clone());
            }
            other => {
                out.insert(key, other.to_string());
            }
        }
    }
}

/// Keys named first when they differ: what was run, then how.
const FIRST: [&str; 3] = ["env", "tasks", "agent.rule"];

/// The keys whose values are not the same in all of `items` (a key some lack differs):
/// [`FIRST`]'s in its order, then the rest in key order.
pub fn differing_keys<'a>(items: impl IntoIterator<Item = &'a Flat>) -> Vec<String> {
    let items: Vec<&Flat> = items.into_iter().collect();
    let keys: BTreeSet<&String> = items.iter().flat_map(|f| f.keys()).collect();
    let mut differ: Vec<String> = keys
        .into_iter()
        .filter(|k| {
            let values: BTreeSet<Option<&String>> = items.iter().map(|f| f.get(*k)).collect();
            values.len() > 1
        })
        .cloned()
        .collect();
    differ.sort_by_key(|k| FIRST.iter().position(|f| f == k).unwrap_or(FIRST.len()));
    differ
}

/// Orders two values of one key: as numbers where both are, else as text.
fn compare_values(a: Option<&String>, b: Option<&String>) -> std::cmp::Ordering {
    let num = |v: Option<&String>| v.and_then(|v| v.parse::<f64>().ok());
    match (num(a), num(b)) {
        (Some(x), Some(y)) => x.total_cmp(&y),
        _ => a.cmp(&b),
    }
}

/// `key=value` for each of `keys`, space separated. A key is shown without its section
/// (`learning_rate`, not `agent.learning_rate`) where no other of `keys` shares the rest;
/// a key `flat` lacks shows as `key=none`.
pub fn describe(flat: &Flat, keys: &[String]) -> String {
    let rest = |k: &str| {
        k.split_once('.')
            .map_or(k.to_string(), |(_, r)| r.to_string())
    };
    keys.iter()
        .map(|k| {
            let short = rest(k);
            let clash = keys.iter().any(|o| o != k && rest(o) == short);
            let shown = if clash { k.clone() } else { short };
            let value = flat.get(k).map_or("none", String::as_str);
            format!("{shown}={value}")
        })
        .collect::<Vec<_>>()
        .join(" ")
}

/// Items with equal identities, in the order they came.
pub struct Group<T> {
    pub identity: Flat,
    pub members: Vec<T>,
    /// The differing keys' values ([`describe`]); empty with a single group.
    pub name: String,
}

/// Groups `items` by identity and names each group by the keys that differ between the
/// groups (returned too); groups are ordered by those keys' values.
pub fn group<T>(items: Vec<(Flat, T)>) -> (Vec<Group<T>>, Vec<String>) {
    let mut groups: Vec<Group<T>> = Vec::new();
    for (identity, item) in items {
        match groups.iter_mut().find(|g| g.identity == identity) {
            Some(g) => g.members.push(item),
            None => groups.push(Group {
                identity,
                members: vec![item],
                name: String::new(),
            }),
        }
    }
    let keys = differing_keys(groups.iter().map(|g| &g.identity));
    groups.sort_by(|a, b| {
        keys.iter()
            .map(|k| compare_values(a.identity.get(k), b.identity.get(k)))
            .find(|o| o.is_ne())
            .unwrap_or(std::cmp::Ordering::Equal)
    });
    for g in &mut groups {
        g.name = describe(&g.identity, &keys);
    }
    (groups, keys)
}

/// What makes two run directories "the same run", for `plot runs` and `report` alike:
/// the same folder (equal canonical paths: a symlink, or one path given twice), or the
/// same config, environment (and task set) and seed: a copy of a run, which would
/// otherwise count as a second seed and shrink every interval. Training is seeded, so a
/// copy adds no evidence.
#[derive(Clone, Debug)]
pub struct RunId {
    pub canonical: PathBuf,
    /// [`flatten`]'s keys plus `env` (and `tasks` of a multitask run).
    pub identity: Flat,
    /// `None` (no seed in `run.json`) matches by path only.
    pub seed: Option<u64>,
}

impl RunId {
    pub fn new(dir: &Path, identity: Flat, seed: Option<u64>) -> Self {
        Self {
            canonical: std::fs::canonicalize(dir).unwrap_or_else(|_| dir.to_path_buf()),
            identity,
            seed,
        }
    }
}

/// `items` with each run counted once: the first found of a set of the same run
/// ([`RunId`]) is kept, in order. The rest come back as (dropped, the one kept) for
/// [`note_duplicates`]; a duplicate is not an error, a double count would be.
pub fn dedup<T>(items: Vec<(RunId, PathBuf, T)>) -> (Vec<T>, Vec<(PathBuf, PathBuf)>) {
    let mut paths: BTreeMap<PathBuf, PathBuf> = BTreeMap::new();
    let mut contents: BTreeMap<(Flat, u64), PathBuf> = BTreeMap::new();
    let (mut kept, mut dropped) = (Vec::new(), Vec::new());
    for (id, dir, item) in items {
        let by_content = id
            .seed
            .and_then(|s| contents.get(&(id.identity.clone(), s)));
        if let Some(first) = paths.get(&id.canonical).or(by_content) {
            dropped.push((dir, first.clone()));
            continue;
        }
        paths.insert(id.canonical, dir.clone());
        if let Some(s) = id.seed {
            contents.insert((id.identity, s), dir);
        }
        kept.push(item);
    }
    (kept, dropped)
}

/// One stderr line naming the runs [`dedup`] dropped, if any.
pub fn note_duplicates(dropped: &[(PathBuf, PathBuf)]) {
    if dropped.is_empty() {
        return;
    }
    let pairs: Vec<String> = dropped
        .iter()
        .map(|(d, k)| format!("{} (= {})", d.display(), k.display()))
        .collect();
    eprintln!(
        "note: counted {} duplicate run(s) once (same folder, or same config, environment \
         and seed): {}",
        dropped.len(),
        pairs.join(", ")
    );
}

/// How deep [`walk`] goes below its root: far more than any layout of runs, and a bound
/// should the file system hold something odd.
const MAX_DEPTH: usize = 64;

/// Calls `visit` on `root` and every folder below it, in sorted order, each real folder
/// once: a symlink to a folder already seen (a loop, or a second way to one run) is not
/// followed again. `visit` returns whether to look inside the folder.
pub fn walk(root: &Path, visit: &mut dyn FnMut(&Path) -> bool) -> Result<(), String> {
    let mut seen = BTreeSet::new();
    walk_from(root, 0, &mut seen, visit)
}

fn walk_from(
    dir: &Path,
    depth: usize,
    seen: &mut BTreeSet<PathBuf>,
    visit: &mut dyn FnMut(&Path) -> bool,
) -> Result<(), String> {
    let real = std::fs::canonicalize(dir).map_err(|e| format!("{}: {e}", dir.display()))?;
    if !seen.insert(real) {
        return Ok(());
    }
    if depth > MAX_DEPTH {
        return Err(format!(
            "{}: folders nested more than {MAX_DEPTH} deep; point at the runs' folder",
            dir.display()
        ));
    }
    if !visit(dir) {
        return Ok(());
    }
    for d in subdirs(dir)? {
        walk_from(&d, depth + 1, seen, visit)?;
    }
    Ok(())
}

/// The folders in `dir`, sorted (so runs are found in the same order on every machine),
/// for the searches of `plot runs` and `report`.
pub fn subdirs(dir: &Path) -> Result<Vec<PathBuf>, String> {
    let entries = std::fs::read_dir(dir).map_err(|e| format!("{}: {e}", dir.display()))?;
    let mut subdirs: Vec<PathBuf> = entries
        .flatten()
        .map(|e| e.path())
        .filter(|p| p.is_dir())
        .collect();
    subdirs.sort();
    Ok(subdirs)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn flat(pairs: &[(&str, &str)]) -> Flat {
        pairs
            .iter()
            .map(|(k, v)| (k.to_string(), v.to_string()))
            .collect()
    }

    #[test]
    fn flatten_names_nested_keys_and_prints_values_as_toml() {
        let mut config = Config::preset("pendulum").unwrap();
        config.agent.learning_rate = 0.001;
        let f = flatten(&config);
        assert_eq!(f["agent.rule"], "psplus");
        assert_eq!(f["agent.learning_rate"], "0.001");
        assert_eq!(f["agent.actor.width"], "64");
        assert_eq!(f["train.total_steps"], "10000");
        assert_eq!(f["agent.capture_update"], "false");
        // An unset Option is absent, not a made-up value.
        assert!(!f.contains_key("agent.value_support"));
    }

    #[test]
    fn groups_split_by_any_key_and_are_named_by_the_differing_ones() {
        let base = [("agent.rule", "td"), ("agent.learning_rate", "0.0003")];
        let other = [("agent.rule", "td"), ("agent.learning_rate", "0.001")];
        // As numbers, 0.0003 < 0.001 < 0.01, though "0.01" < "0.001" as text.
        let third = [("agent.rule", "td"), ("agent.learning_rate", "0.01")];
        let runs = vec![
            (flat(&third), "c0"),
            (flat(&other), "b0"),
            (flat(&base), "a0"),
            (flat(&other), "b1"),
            (flat(&base), "a1"),
        ];
        let (groups, keys) = group(runs);
        assert_eq!(keys, ["agent.learning_rate"]);
        assert_eq!(groups.len(), 3);
        assert_eq!(groups[0].members, ["a0", "a1"]);
        assert_eq!(groups[1].members, ["b0", "b1"]);
        assert_eq!(groups[0].name, "learning_rate=0.0003");
        assert_eq!(groups[1].name, "learning_rate=0.001");
        assert_eq!(groups[2].name, "learning_rate=0.01");
        // The rule and the environment come first in a name.
        let psplus = [("agent.rule", "psplus"), ("agent.learning_rate", "0.001")];
        let mut on_cheetah = flat(&base);
        on_cheetah.insert("env".into(), "cheetah".into());
        let mut on_pendulum = flat(&psplus);
        on_pendulum.insert("env".into(), "pendulum".into());
        let (groups, keys) = group(vec![(on_pendulum, 0), (on_cheetah, 1)]);
        assert_eq!(keys, ["env", "agent.rule", "agent.learning_rate"]);
        assert_eq!(groups[0].name, "env=cheetah rule=td learning_rate=0.0003");
        // One group: nothing differs, no name.
        let (one, keys) = group(vec![(flat(&base), 0), (flat(&base), 1)]);
        assert!(keys.is_empty() && one.len() == 1 && one[0].name.is_empty());
    }

    #[test]
    fn names_keep_the_section_where_the_rest_is_ambiguous_and_mark_missing_keys() {
        let a = flat(&[("agent.actor.width", "64"), ("agent.critic.width", "64")]);
        let b = flat(&[("agent.actor.width", "32"), ("env", "pendulum")]);
        let keys = differing_keys([&a, &b]);
        assert_eq!(
            keys,
            ["env", "agent.actor.width", "agent.critic.width"],
            "a key one side lacks differs"
        );
        assert_eq!(
            describe(&b, &keys),
            "env=pendulum actor.width=32 critic.width=none"
        );
        let c = flat(&[("agent.width", "1"), ("train.width", "2")]);
        let keys = ["agent.width".to_string(), "train.width".to_string()];
        assert_eq!(describe(&c, &keys), "agent.width=1 train.width=2");
    }
}
