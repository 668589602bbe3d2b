//! The book (`docs/`) cannot drift from the code: its CLI reference is what the clap
//! definitions generate, the man pages come from the same source, every relative link
//! and anchor of the book and the README resolves, every page is in SUMMARY.md, and
//! every quick command block (```` ```sh,test ````) runs as written.

mod common;
use common::{stderr, stdout, successrl};
use std::collections::BTreeSet;
use std::fs;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::{Duration, Instant};

const ROOT: &str = env!("CARGO_MANIFEST_DIR");

/// Every Markdown file of the book, then the README.
fn pages() -> Vec<PathBuf> {
    fn walk(dir: &Path, out: &mut Vec<PathBuf>) {
        let mut entries: Vec<_> = fs::read_dir(dir)
            .unwrap()
            .map(|e| e.unwrap().path())
            .collect();
        entries.sort();
        for p in entries {
            // The figures' link into the book is not part of its text.
            if p.is_symlink() {
                continue;
            }
            if p.is_dir() {
                walk(&p, out);
            } else if p.extension().is_some_and(|e| e == "md") {
                out.push(p);
            }
        }
    }
    let mut out = vec![];
    walk(&Path::new(ROOT).join("docs/src"), &mut out);
    out.push(Path::new(ROOT).join("README.md"));
    out
}

/// The text outside fenced code blocks and inline code spans.
fn prose(text: &str) -> String {
    let mut out = String::new();
    let mut fenced = false;
    for line in text.lines() {
        if line.trim_start().starts_with("```") {
            fenced = !fenced;
            continue;
        }
        if !fenced {
            let mut inline = false;
            for c in line.chars() {
                if c == '`' {
                    inline = !inline;
                } else if !inline {
                    out.push(c);
                }
            }
            out.push('\n');
        }
    }
    out
}

/// mdBook's heading ids: lowercase, alphanumerics, `-` and `_` kept, whitespace to `-`,
/// everything else dropped (inline code keeps its text).
fn heading_ids(text: &str) -> BTreeSet<String> {
    let mut ids = BTreeSet::new();
    let mut fenced = false;
    for line in text.lines() {
        if line.trim_start().starts_with("```") {
            fenced = !fenced;
        }
        if fenced || !line.starts_with('#') {
            continue;
        }
        let title = line.trim_start_matches('#').trim();
        let id: String = title
            .chars()
            .filter_map(|c| {
                if c.is_whitespace() {
                    Some('-')
                } else if c.is_alphanumeric() || c == '_' || c == '-' {
                    Some(c.to_lowercase().next().unwrap())
                } else {
                    None
                }
            })
            .collect();
        ids.insert(id);
    }
    ids
}

/// `(target, line)` of every `](target)` link in the prose.
fn links(text: &str) -> Vec<(String, usize)> {
    let mut out = vec![];
    for (n, line) in prose(text).lines().enumerate() {
        let mut rest = line;
        while let Some(i) = rest.find("](") {
            let after = &rest[i + 2..];
            let Some(j) = after.find(')') else { break };
            out.push((after[..j].to_string(), n + 1));
            rest = &after[j..];
        }
    }
    out
}

#[test]
fn the_cli_reference_is_what_the_definitions_generate() {
    let o = successrl(&["help-markdown"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let path = Path::new(ROOT).join("docs/src/reference/cli.md");
    let checked_in = fs::read_to_string(&path).unwrap();
    assert!(
        checked_in == stdout(&o),
        "{} is out of date: `make docs` regenerates it (successrl help-markdown)",
        path.display()
    );
    for command in [
        "successrl train",
        "successrl bench learn",
        "successrl sweep",
    ] {
        assert!(checked_in.contains(&format!("## `{command}`")), "{command}");
    }
}

#[test]
fn man_pages_come_from_the_same_definitions() {
    let dir = tempfile::tempdir().unwrap();
    let o = successrl(&["help-man", dir.path().to_str().unwrap()]);
    assert!(o.status.success(), "{}", stderr(&o));
    let page = |name: &str| fs::read_to_string(dir.path().join(name)).unwrap();
    assert!(page("successrl.1").contains(".TH successrl"));
    let learn = page("successrl-bench-learn.1");
    assert!(
        learn.contains(".TH successrl-bench-learn") && learn.contains("eval\\-every"),
        "{learn}"
    );
    // One page per command of the reference.
    let reference = fs::read_to_string(Path::new(ROOT).join("docs/src/reference/cli.md")).unwrap();
    let commands = reference
        .lines()
        .filter(|l| l.starts_with("## `successrl"))
        .count();
    let pages = fs::read_dir(dir.path()).unwrap().count();
    assert_eq!(
        pages, commands,
        "man pages against the reference's commands"
    );
}

#[test]
fn every_link_and_anchor_resolves() {
    let mut broken = vec![];
    for page in pages() {
        let text = fs::read_to_string(&page).unwrap();
        let dir = page.parent().unwrap();
        for (target, line) in links(&text) {
            if target.starts_with("http://")
                || target.starts_with("https://")
                || target.starts_with("mailto:")
            {
                continue;
            }
            let (file, anchor) = target.split_once('#').unwrap_or((&target, ""));
            let resolved = if file.is_empty() {
                page.clone()
            } else {
                dir.join(file)
            };
            let at = format!(
                "{}:{line}: {target}",
                page.strip_prefix(ROOT).unwrap().display()
            );
            if !resolved.exists() {
                broken.push(format!("{at} (no such file)"));
                continue;
            }
            if !anchor.is_empty() {
                let ids = heading_ids(&fs::read_to_string(&resolved).unwrap());
                if !ids.contains(anchor) {
                    broken.push(format!("{at} (no heading with that id)"));
                }
            }
        }
        for (n, line) in text.lines().enumerate() {
            if let Some(i) = line.find("{{#include ") {
                let spec = line[i + 11..].split("}}").next().unwrap().trim();
                let file = spec.split(':').next().unwrap();
                if !dir.join(file).is_file() {
                    broken.push(format!("{}:{}: include {file}", page.display(), n + 1));
                }
            }
        }
    }
    assert!(broken.is_empty(), "broken links:\n{}", broken.join("\n"));
}

#[test]
fn every_page_is_in_the_summary() {
    let src = Path::new(ROOT).join("docs/src");
    let summary = fs::read_to_string(src.join("SUMMARY.md")).unwrap();
    let listed: BTreeSet<PathBuf> = links(&summary)
        .into_iter()
        .map(|(t, _)| src.join(t))
        .collect();
    for page in pages() {
        if page.starts_with(&src) && !page.ends_with("SUMMARY.md") {
            assert!(
                listed.contains(&page),
                "{} is not in SUMMARY.md",
                page.display()
            );
        }
    }
    for p in &listed {
        assert!(
            p.is_file(),
            "SUMMARY.md lists {}, which does not exist",
            p.display()
        );
    }
}

/// Each ```` ```sh,test ```` block of the book runs with `bash -euo pipefail` from a
/// scratch folder that holds the repository's `examples/` and `configs/`, with the
/// built `successrl` first on `PATH`, and must end well within a minute.
#[test]
fn the_books_quick_commands_run() {
    let bin = PathBuf::from(env!("CARGO_BIN_EXE_successrl"));
    let path = format!(
        "{}:{}",
        bin.parent().unwrap().display(),
        std::env::var("PATH").unwrap_or_default()
    );
    let mut blocks = 0;
    for page in pages() {
        let text = fs::read_to_string(&page).unwrap();
        let mut block: Option<(usize, String)> = None;
        for (n, line) in text.lines().enumerate() {
            match &mut block {
                None if line.trim() == "```sh,test" => block = Some((n + 1, String::new())),
                Some((start, body)) if line.trim() == "```" => {
                    let dir = tempfile::tempdir().unwrap();
                    for shared in ["examples", "configs"] {
                        std::os::unix::fs::symlink(
                            Path::new(ROOT).join(shared),
                            dir.path().join(shared),
                        )
                        .unwrap();
                    }
                    let started = Instant::now();
                    let o = Command::new("bash")
                        .args(["-euo", "pipefail", "-c", body])
                        .current_dir(dir.path())
                        .env("PATH", &path)
                        .output()
                        .unwrap();
                    let at = format!("{}:{start}", page.strip_prefix(ROOT).unwrap().display());
                    assert!(
                        o.status.success(),
                        "{at}:\n{body}\n{}{}",
                        stdout(&o),
                        stderr(&o)
                    );
                    assert!(
                        started.elapsed() < Duration::from_secs(60),
                        "{at} is not quick"
                    );
                    blocks += 1;
                    block = None;
                }
                Some((_, body)) => {
                    body.push_str(line);
                    body.push('\n');
                }
                None => {}
            }
        }
    }
    assert!(
        blocks >= 2,
        "the book's quick commands were not found ({blocks})"
    );
}
