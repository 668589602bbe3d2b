//! Dependencies between modules point one way: no module cycle in any of [`ROOTS`].
//!
//! Every `.rs` file under a root is a module (`a.rs` and `a/mod.rs` are `a`, `lib.rs`
//! and `main.rs` the crate). Each `crate::…` and `super::…` path of its code (`use`
//! lines with their `{…}` groups, and paths inline in expressions and types; comments
//! and literals are skipped) names the module file of its longest existing prefix: an
//! edge from the file's module to that one. Edges between a module and its ancestors or
//! descendants are not dependencies between concepts (a child reads its parent's
//! helpers, a parent declares and dispatches to its children), so they are left out;
//! any cycle among the rest fails the test, named `a → b → c → a` with the line of each
//! edge's first use (marked where only `#[cfg(test)]` code uses it: a cycle all the
//! same, but one that no build outside the tests has).
//!
//! This is a textual check, not name resolution: re-exports, `self::` paths and
//! paths through imported names are not followed.

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};

/// Source trees checked, relative to the workspace root, each as its own crate.
const ROOTS: &[&str] = &["src", "deep/src"];

/// A module: its path below the crate root (`[]` is the crate root).
type Module = Vec<String>;

fn name(module: &Module) -> String {
    match module.is_empty() {
        true => "crate".into(),
        false => module.join("::"),
    }
}

/// Where one edge is first used: the file (below its root), the line, and whether
/// only test code (`#[cfg(test)]` items) uses it.
type Site = (PathBuf, usize, bool);

struct Graph {
    modules: BTreeSet<Module>,
    /// `from → to` with the first place it is used.
    edges: BTreeMap<Module, BTreeMap<Module, Site>>,
}

/// The module of a source file below `root`.
fn module_of(root: &Path, file: &Path) -> Module {
    let rel = file.strip_prefix(root).expect("a file below its root");
    let mut parts: Vec<String> = rel
        .iter()
        .map(|p| p.to_string_lossy().into_owned())
        .collect();
    let last = parts.pop().expect("a file name");
    let stem = last.strip_suffix(".rs").expect("a .rs file");
    let at_top = parts.is_empty();
    if !(stem == "mod" || (at_top && (stem == "lib" || stem == "main"))) {
        parts.push(stem.to_string());
    }
    parts
}

fn rust_files(dir: &Path, out: &mut Vec<PathBuf>) {
    let mut entries: Vec<PathBuf> = std::fs::read_dir(dir)
        .unwrap_or_else(|e| panic!("{}: {e}", dir.display()))
        .map(|e| e.expect("a directory entry").path())
        .collect();
    entries.sort();
    for path in entries {
        if path.is_dir() {
            rust_files(&path, out);
        } else if path.extension().is_some_and(|e| e == "rs") {
            out.push(path);
        }
    }
}

fn is_ident(c: char) -> bool {
    c.is_alphanumeric() || c == '_'
}

/// `source` with comments and string, byte and character literals blanked (newlines
/// kept, so lines still count), leaving only code.
fn code_only(source: &str) -> String {
    let s: Vec<char> = source.chars().collect();
    let mut out = String::with_capacity(source.len());
    let blank = |out: &mut String, c: char| out.push(if c == '\n' { '\n' } else { ' ' });
    let mut i = 0;
    while i < s.len() {
        let c = s[i];
        let next = s.get(i + 1).copied();
        if c == '/' && next == Some('/') {
            while i < s.len() && s[i] != '\n' {
                blank(&mut out, s[i]);
                i += 1;
            }
        } else if c == '/' && next == Some('*') {
            // Block comments nest in Rust.
            let mut depth = 0;
            while i < s.len() {
                if s[i] == '/' && s.get(i + 1) == Some(&'*') {
                    depth += 1;
                    out.push_str("  ");
                    i += 2;
                } else if s[i] == '*' && s.get(i + 1) == Some(&'/') {
                    depth -= 1;
                    out.push_str("  ");
                    i += 2;
                    if depth == 0 {
                        break;
                    }
                } else {
                    blank(&mut out, s[i]);
                    i += 1;
                }
            }
        } else if let Some(end) = raw_string_end(&s, i) {
            for &c in &s[i..end] {
                blank(&mut out, c);
            }
            i = end;
        } else if c == '"' {
            blank(&mut out, c);
            i += 1;
            while i < s.len() && s[i] != '"' {
                let step = if s[i] == '\\' { 2 } else { 1 };
                for &c in s.iter().skip(i).take(step) {
                    blank(&mut out, c);
                }
                i += step;
            }
            if i < s.len() {
                blank(&mut out, s[i]);
                i += 1;
            }
        } else if c == '\'' && next == Some('\\') {
            // An escaped character literal (`'\n'`, `'\''`, `'\u{…}'`): up to its
            // closing quote, past the escaped character.
            let mut j = i + 3;
            while j < s.len() && s[j] != '\'' {
                j += 1;
            }
            for &c in &s[i..(j + 1).min(s.len())] {
                blank(&mut out, c);
            }
            i = j + 1;
        } else if c == '\'' && s.get(i + 2) == Some(&'\'') {
            out.push_str("   ");
            i += 3;
        } else {
            // Code, or a lifetime's quote.
            out.push(c);
            i += 1;
        }
    }
    out
}

/// The end of a raw string literal (`r"…"`, `r#"…"#`, `br"…"`, `cr"…"`) starting at `i`.
fn raw_string_end(s: &[char], i: usize) -> Option<usize> {
    let prefix_start = |k: usize| k == 0 || !is_ident(s[k - 1]);
    let r = match s[i] {
        'r' if prefix_start(i) => i,
        'b' | 'c' if prefix_start(i) && s.get(i + 1) == Some(&'r') => i + 1,
        _ => return None,
    };
    let mut j = r + 1;
    while s.get(j) == Some(&'#') {
        j += 1;
    }
    if s.get(j) != Some(&'"') {
        return None;
    }
    let hashes = j - r - 1;
    j += 1;
    while j < s.len() {
        if s[j] == '"' && (1..=hashes).all(|h| s.get(j + h) == Some(&'#')) {
            return Some(j + 1 + hashes);
        }
        j += 1;
    }
    Some(s.len())
}

#[derive(Clone, Debug, PartialEq)]
enum Token {
    Ident(String),
    PathSep,
    Punct(char),
}

/// Identifiers, `::` and single punctuation characters, with their lines.
fn tokens(code: &str) -> Vec<(Token, usize)> {
    let s: Vec<char> = code.chars().collect();
    let (mut out, mut line, mut i) = (Vec::new(), 1, 0);
    while i < s.len() {
        let c = s[i];
        if c == '\n' {
            line += 1;
            i += 1;
        } else if c.is_whitespace() {
            i += 1;
        } else if is_ident(c) {
            let start = i;
            while i < s.len() && is_ident(s[i]) {
                i += 1;
            }
            out.push((Token::Ident(s[start..i].iter().collect()), line));
        } else if c == ':' && s.get(i + 1) == Some(&':') {
            out.push((Token::PathSep, line));
            i += 2;
        } else {
            out.push((Token::Punct(c), line));
            i += 1;
        }
    }
    out
}

/// The paths of a use tree or inline path starting at `tokens[at]` (just after its
/// leading `crate::` or the `super::` segments), each as its segments; `self` in a group
/// and `*` name the prefix itself.
fn path_tree(tokens: &[(Token, usize)], at: &mut usize, prefix: &[String], out: &mut Vec<Module>) {
    let mut path = prefix.to_vec();
    loop {
        match tokens.get(*at).map(|t| &t.0) {
            Some(Token::Punct('{')) => {
                *at += 1;
                loop {
                    match tokens.get(*at).map(|t| &t.0) {
                        Some(Token::Punct('}')) | None => {
                            *at += 1;
                            return;
                        }
                        Some(Token::Punct(',')) => *at += 1,
                        _ => {
                            let before = *at;
                            path_tree(tokens, at, &path, out);
                            // Skip what a subtree leaves (`as name`) up to `,` or `}`.
                            while !matches!(
                                tokens.get(*at).map(|t| &t.0),
                                Some(Token::Punct(',' | '}')) | None
                            ) {
                                *at += 1;
                            }
                            if *at == before {
                                *at += 1;
                            }
                        }
                    }
                }
            }
            Some(Token::Ident(segment)) => {
                if segment != "self" {
                    path.push(segment.clone());
                }
                *at += 1;
                if tokens.get(*at).map(|t| &t.0) == Some(&Token::PathSep) {
                    *at += 1;
                    continue;
                }
                out.push(path);
                return;
            }
            _ => {
                // `*`, `<…>` after `::`, or the end.
                out.push(path);
                return;
            }
        }
    }
}

/// Every `crate::…` and `super::…` path of one file, resolved against the module the
/// code sits in (the file's module and the inline `mod name { … }` around it), with
/// its line and whether it is in a `#[cfg(test)]` item.
fn file_paths(file_module: &Module, source: &str) -> Vec<(Module, usize, bool)> {
    let tokens = tokens(&code_only(source));
    let mut out = Vec::new();
    // Inline modules open around the current token: (name, brace depth inside it).
    let mut inline: Vec<(String, usize)> = Vec::new();
    let mut depth = 0;
    // The brace depth of the `#[cfg(test)]` item being read: it ends at its `;` or at
    // the `}` that closes its body.
    let mut test_item: Option<usize> = None;
    let cfg_test = ["#", "[", "cfg", "(", "test", ")", "]"];
    let mut i = 0;
    while i < tokens.len() {
        let (token, line) = (&tokens[i].0, tokens[i].1);
        let text = |t: &Token| match t {
            Token::Ident(w) => w.clone(),
            Token::PathSep => "::".into(),
            Token::Punct(c) => c.to_string(),
        };
        if test_item.is_none()
            && tokens.len() >= i + cfg_test.len()
            && (0..cfg_test.len()).all(|k| text(&tokens[i + k].0) == cfg_test[k])
        {
            test_item = Some(depth);
        }
        match token {
            Token::Punct('{') => {
                depth += 1;
                i += 1;
                continue;
            }
            Token::Punct('}') => {
                if inline.last().is_some_and(|(_, d)| *d == depth) {
                    inline.pop();
                }
                depth -= 1;
                if test_item == Some(depth) {
                    test_item = None;
                }
                i += 1;
                continue;
            }
            Token::Punct(';') if test_item == Some(depth) => test_item = None,
            Token::Ident(word) if word == "mod" => {
                if let (Some((Token::Ident(name), _)), Some((Token::Punct('{'), _))) =
                    (tokens.get(i + 1), tokens.get(i + 2))
                {
                    inline.push((name.clone(), depth + 1));
                    depth += 1;
                    i += 3;
                    continue;
                }
            }
            _ => {}
        }
        let starts_path = |word: &str| {
            matches!(token, Token::Ident(w) if w == word)
                && tokens.get(i + 1).map(|t| &t.0) == Some(&Token::PathSep)
                && !(i > 0 && tokens[i - 1].0 == Token::PathSep)
        };
        let mut here: Module = file_module.clone();
        here.extend(inline.iter().map(|(n, _)| n.clone()));
        let base = if starts_path("crate") {
            i += 2;
            Some(Vec::new())
        } else if starts_path("super") {
            let mut base = here;
            while tokens.get(i).map(|t| &t.0) == Some(&Token::Ident("super".into()))
                && tokens.get(i + 1).map(|t| &t.0) == Some(&Token::PathSep)
            {
                base.pop();
                i += 2;
            }
            Some(base)
        } else {
            None
        };
        match base {
            Some(base) => {
                let mut paths = Vec::new();
                path_tree(&tokens, &mut i, &base, &mut paths);
                let test = test_item.is_some();
                out.extend(paths.into_iter().map(|p| (p, line, test)));
            }
            None => i += 1,
        }
    }
    out
}

/// The module graph of the crate whose sources are under `root`.
fn graph(root: &Path) -> Graph {
    let mut files = Vec::new();
    rust_files(root, &mut files);
    let modules: BTreeSet<Module> = files.iter().map(|f| module_of(root, f)).collect();
    let mut edges: BTreeMap<Module, BTreeMap<Module, Site>> = BTreeMap::new();
    for file in &files {
        let from = module_of(root, file);
        let source =
            std::fs::read_to_string(file).unwrap_or_else(|e| panic!("{}: {e}", file.display()));
        let rel = file.strip_prefix(root).expect("a file below its root");
        for (path, line, test) in file_paths(&from, &source) {
            // The longest prefix that is a module file (the crate root always is).
            let to = (0..=path.len())
                .rev()
                .map(|n| path[..n].to_vec())
                .find(|p| modules.contains(p))
                .unwrap_or_default();
            let related = from.starts_with(&to) || to.starts_with(&from);
            if related {
                continue;
            }
            // The first use, or the first outside test code.
            let site = edges.entry(from.clone()).or_default().entry(to);
            let site = site.or_insert_with(|| (rel.to_path_buf(), line, test));
            if site.2 && !test {
                *site = (rel.to_path_buf(), line, test);
            }
        }
    }
    Graph { modules, edges }
}

/// The strongly connected components of more than one module (Tarjan's algorithm).
fn cyclic_components(g: &Graph) -> Vec<Vec<Module>> {
    struct State<'a> {
        g: &'a Graph,
        index: BTreeMap<&'a Module, usize>,
        low: BTreeMap<&'a Module, usize>,
        stack: Vec<&'a Module>,
        on_stack: BTreeSet<&'a Module>,
        out: Vec<Vec<Module>>,
    }
    fn visit<'a>(st: &mut State<'a>, v: &'a Module) {
        let n = st.index.len();
        st.index.insert(v, n);
        st.low.insert(v, n);
        st.stack.push(v);
        st.on_stack.insert(v);
        for w in st.g.edges.get(v).into_iter().flat_map(|e| e.keys()) {
            if !st.index.contains_key(w) {
                visit(st, w);
                let low = st.low[v].min(st.low[w]);
                st.low.insert(v, low);
            } else if st.on_stack.contains(w) {
                let low = st.low[v].min(st.index[w]);
                st.low.insert(v, low);
            }
        }
        if st.low[v] == st.index[v] {
            let mut component = Vec::new();
            loop {
                let w = st.stack.pop().expect("v is on the stack");
                st.on_stack.remove(w);
                component.push(w.clone());
                if w == v {
                    break;
                }
            }
            if component.len() > 1 {
                component.sort();
                st.out.push(component);
            }
        }
    }
    let mut st = State {
        g,
        index: BTreeMap::new(),
        low: BTreeMap::new(),
        stack: Vec::new(),
        on_stack: BTreeSet::new(),
        out: Vec::new(),
    };
    for v in &g.modules {
        if !st.index.contains_key(v) {
            visit(&mut st, v);
        }
    }
    st.out.sort();
    st.out
}

/// A shortest cycle through `start` within `component`, from `start` back to it.
fn shortest_cycle(g: &Graph, component: &[Module], start: &Module) -> Vec<Module> {
    let inside: BTreeSet<&Module> = component.iter().collect();
    let mut parent: BTreeMap<&Module, &Module> = BTreeMap::new();
    let mut queue = std::collections::VecDeque::from([start]);
    while let Some(v) = queue.pop_front() {
        for w in g.edges.get(v).into_iter().flat_map(|e| e.keys()) {
            if w == start {
                let mut cycle = vec![start.clone()];
                let mut at = v;
                while at != start {
                    cycle.push(at.clone());
                    at = parent[at];
                }
                cycle.push(start.clone());
                let n = cycle.len();
                cycle[1..n - 1].reverse();
                return cycle;
            }
            if inside.contains(w) && !parent.contains_key(w) && w != start {
                parent.insert(w, v);
                queue.push_back(w);
            }
        }
    }
    unreachable!("every module of a strongly connected component lies on a cycle")
}

/// Each cyclic component of the graph as text: its modules, then a shortest cycle
/// through each of them (without repeats) with the first use of every edge.
fn cycles(g: &Graph, root: &str) -> Vec<String> {
    let mut out = Vec::new();
    for component in cyclic_components(g) {
        let names: Vec<String> = component.iter().map(name).collect();
        let mut text = format!("{root}: {} depend on each other:", names.join(", "));
        let mut seen: BTreeSet<Vec<Module>> = BTreeSet::new();
        for start in &component {
            let cycle = shortest_cycle(g, &component, start);
            // The same cycle read from another of its modules.
            let mut ring = cycle[..cycle.len() - 1].to_vec();
            let first = ring.iter().enumerate().min_by_key(|(_, m)| *m).unwrap().0;
            ring.rotate_left(first);
            if !seen.insert(ring) {
                continue;
            }
            let names: Vec<String> = cycle.iter().map(name).collect();
            text += &format!("\n  {}", names.join(" → "));
            for pair in cycle.windows(2) {
                let (file, line, test) = &g.edges[&pair[0]][&pair[1]];
                let file = Path::new(root).join(file);
                let test = if *test { " (test code only)" } else { "" };
                text += &format!(
                    "\n    {} → {}: {}:{line}{test}",
                    name(&pair[0]),
                    name(&pair[1]),
                    file.display()
                );
            }
        }
        out.push(text);
    }
    out
}

#[test]
fn no_module_cycle() {
    let workspace = Path::new(env!("CARGO_MANIFEST_DIR"));
    let mut found = Vec::new();
    for root in ROOTS {
        let g = graph(&workspace.join(root));
        assert!(g.modules.len() > 1, "{root}: no modules found");
        let c = cycles(&g, root);
        eprintln!(
            "{root}: {} modules, {} cyclic group(s)",
            g.modules.len(),
            c.len()
        );
        found.extend(c);
    }
    assert!(
        found.is_empty(),
        "module cycles (dependencies must point one way; see tests/modules.rs):\n{}",
        found.join("\n")
    );
}

/// The checker on a small tree: grouped uses, inline paths, `super::` from inline
/// modules, and ancestors left out.
#[test]
fn the_checker_finds_cycles_and_only_cycles() {
    let dir = tempfile::tempdir().unwrap();
    let write = |rel: &str, text: &str| {
        let path = dir.path().join(rel);
        std::fs::create_dir_all(path.parent().unwrap()).unwrap();
        std::fs::write(path, text).unwrap();
    };
    write("main.rs", "mod a;\nmod b;\nmod c;\nuse crate::a::x;\n");
    write(
        "a/mod.rs",
        "//! crate::c::never (a comment)\nmod inner;\nuse crate::{b::{self, y as z}, a::inner::q};\n",
    );
    write(
        "a/inner.rs",
        "use super::helper;\nfn f() { let s = \"crate::c\"; let r = r#\"crate::c\"#; }\n",
    );
    write(
        "b.rs",
        "fn f<'a>(x: &'a str) -> char {\n    let _ = crate::c::run(x);\n    'c'\n}\n",
    );
    write(
        "c.rs",
        "#[cfg(test)]\nmod tests {\n    use super::*;\n    fn g() { super::super::a::h(); }\n}\n",
    );
    let g = graph(dir.path());
    let module = |s: &str| s.split("::").map(String::from).collect::<Module>();
    let targets = |from: &str| -> Vec<String> {
        let edges = g.edges.get(&module(from));
        edges.into_iter().flat_map(|e| e.keys()).map(name).collect()
    };
    assert_eq!(
        targets("a"),
        ["b"],
        "a's own child and the comment are not edges"
    );
    assert!(
        targets("a::inner").is_empty(),
        "a child's super:: and literals"
    );
    assert_eq!(targets("b"), ["c"]);
    assert_eq!(targets("c"), ["a"], "super:: of an inline module");
    let found = cycles(&g, "t");
    assert_eq!(found.len(), 1, "{found:?}");
    assert!(found[0].starts_with("t: a, b, c depend on each other:\n  a → b → c → a\n"));
    assert!(found[0].contains("b → c: t/b.rs:2\n"), "{}", found[0]);
    assert!(
        found[0].contains("c → a: t/c.rs:4 (test code only)"),
        "{}",
        found[0]
    );
}
