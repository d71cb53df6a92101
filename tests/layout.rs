//! The layout a reader relies on (ARCHITECTURE.md), checked over the source itself:
//! - no import cycle between the crate's folders (`src/X/` and `src/X.rs`) or between its files;
//! - ARCHITECTURE.md's map names every folder and top-level file of src/, and only paths that exist;
//! - every dependency of Cargo.toml is used (as `cargo machete` would check, without installing it).
//!
//! An edge is a path to another file's module: in a `use`, or written out in code (`crate::x::f`,
//! `super::y::T`). `pub use` is an alias, not an edge: a path through it is followed to the file
//! that defines the item. `#[cfg(test)]` items are left out: unit tests sit beside their code and may
//! use test support from anywhere. Paths inside macro calls are not seen.

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};

use syn::visit::Visit;

fn src() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("src")
}

/// One file of a crate: its module path from the crate root, its syntax, and what it re-exports.
struct FileModule {
    file: PathBuf,
    path: Vec<String>,
    syntax: syn::File,
    /// Modules declared in this file with `mod x;`.
    children: BTreeSet<String>,
    /// `pub use` aliases: name (or `*` for globs, keyed by prefix) → absolute path.
    reexports: BTreeMap<String, Vec<String>>,
    globs: Vec<Vec<String>>,
}

fn is_cfg_test(attrs: &[syn::Attribute]) -> bool {
    attrs.iter().any(|a| {
        a.path().is_ident("cfg")
            && a.parse_args::<syn::Meta>()
                .is_ok_and(|m| m.path().is_ident("test"))
    })
}

fn item_attrs(item: &syn::Item) -> &[syn::Attribute] {
    match item {
        syn::Item::Const(i) => &i.attrs,
        syn::Item::Enum(i) => &i.attrs,
        syn::Item::Fn(i) => &i.attrs,
        syn::Item::Impl(i) => &i.attrs,
        syn::Item::Macro(i) => &i.attrs,
        syn::Item::Mod(i) => &i.attrs,
        syn::Item::Static(i) => &i.attrs,
        syn::Item::Struct(i) => &i.attrs,
        syn::Item::Trait(i) => &i.attrs,
        syn::Item::Type(i) => &i.attrs,
        syn::Item::Union(i) => &i.attrs,
        syn::Item::Use(i) => &i.attrs,
        _ => &[],
    }
}

/// The file modules of the crate rooted at `root` (src/lib.rs or src/main.rs), following `mod x;`.
fn crate_modules(root: &Path) -> Vec<FileModule> {
    let mut out = Vec::new();
    let mut pending = vec![(root.to_owned(), Vec::<String>::new())];
    while let Some((file, path)) = pending.pop() {
        let text = std::fs::read_to_string(&file)
            .unwrap_or_else(|e| panic!("reading {}: {e}", file.display()));
        let syntax =
            syn::parse_file(&text).unwrap_or_else(|e| panic!("parsing {}: {e}", file.display()));
        let stem = file.file_stem().and_then(|s| s.to_str()).unwrap_or("");
        let dir = if matches!(stem, "mod" | "lib" | "main") {
            file.parent().expect("a parent").to_owned()
        } else {
            file.with_extension("")
        };
        let mut children = BTreeSet::new();
        for item in &syntax.items {
            if let syn::Item::Mod(m) = item {
                if m.content.is_none() && !is_cfg_test(&m.attrs) {
                    let name = m.ident.to_string();
                    let flat = dir.join(format!("{name}.rs"));
                    let nested = dir.join(&name).join("mod.rs");
                    let child = if flat.is_file() { flat } else { nested };
                    let mut child_path = path.clone();
                    child_path.push(name.clone());
                    pending.push((child, child_path));
                    children.insert(name);
                }
            }
        }
        let mut module = FileModule {
            file,
            path,
            syntax,
            children,
            reexports: BTreeMap::new(),
            globs: Vec::new(),
        };
        let reexports: Vec<_> = module
            .syntax
            .items
            .iter()
            .filter_map(|item| match item {
                syn::Item::Use(u) if !matches!(u.vis, syn::Visibility::Inherited) => Some(u),
                _ => None,
            })
            .flat_map(|u| flatten_use(&u.tree))
            .collect();
        for (segments, name) in reexports {
            let Some(target) = absolute(&module, &[], &segments) else {
                continue;
            };
            match name {
                Some(name) => {
                    module.reexports.insert(name, target);
                }
                None => module.globs.push(target),
            }
        }
        out.push(module);
    }
    out
}

/// A use tree as paths: each with the name it binds (`None` for a glob).
fn flatten_use(tree: &syn::UseTree) -> Vec<(Vec<String>, Option<String>)> {
    fn walk(
        tree: &syn::UseTree,
        prefix: &mut Vec<String>,
        out: &mut Vec<(Vec<String>, Option<String>)>,
    ) {
        match tree {
            syn::UseTree::Path(p) => {
                prefix.push(p.ident.to_string());
                walk(&p.tree, prefix, out);
                prefix.pop();
            }
            syn::UseTree::Name(n) if n.ident == "self" => {
                let name = prefix.last().cloned();
                out.push((prefix.clone(), name));
            }
            syn::UseTree::Name(n) => {
                let mut path = prefix.clone();
                path.push(n.ident.to_string());
                out.push((path, Some(n.ident.to_string())));
            }
            syn::UseTree::Rename(r) => {
                let mut path = prefix.clone();
                path.push(r.ident.to_string());
                out.push((path, Some(r.rename.to_string())));
            }
            syn::UseTree::Glob(_) => out.push((prefix.clone(), None)),
            syn::UseTree::Group(g) => {
                for tree in &g.items {
                    walk(tree, prefix, out);
                }
            }
        }
    }
    let mut out = Vec::new();
    walk(tree, &mut Vec::new(), &mut out);
    out
}

/// `segments` as written in `module` (inside the inline modules `inline`) made absolute from the
/// crate root; `None` for another crate's path.
fn absolute(module: &FileModule, inline: &[String], segments: &[String]) -> Option<Vec<String>> {
    let first = segments.first()?;
    let mut here: Vec<String> = module.path.iter().chain(inline).cloned().collect();
    let mut rest = segments;
    match first.as_str() {
        "crate" => {
            here.clear();
            rest = &segments[1..];
        }
        "self" | "super" => {
            while let Some(s) = rest.first() {
                match s.as_str() {
                    "self" => {}
                    "super" => {
                        here.pop()?;
                    }
                    _ => break,
                }
                rest = &rest[1..];
            }
        }
        name if inline.is_empty() && module.children.contains(name) => {}
        _ => return None,
    }
    here.extend(rest.iter().cloned());
    Some(here)
}

/// The file module that defines what `path` names, following `pub use` aliases.
fn resolve(modules: &[FileModule], path: &[String], depth: usize) -> Option<usize> {
    let (at, found) = modules
        .iter()
        .enumerate()
        .filter(|(_, m)| path.starts_with(&m.path))
        .max_by_key(|(_, m)| m.path.len())?;
    let rest = &path[found.path.len()..];
    if depth < 8 {
        if let Some(name) = rest.first() {
            if let Some(target) = found.reexports.get(name) {
                let mut aliased = target.clone();
                aliased.extend(rest[1..].iter().cloned());
                return resolve(modules, &aliased, depth + 1).or(Some(at));
            }
            for glob in &found.globs {
                let mut aliased = glob.clone();
                aliased.extend(rest.iter().cloned());
                if let Some(target) = resolve(modules, &aliased, depth + 1) {
                    if modules[target].path.len() > glob.len() || rest.len() == 1 {
                        return Some(target);
                    }
                }
            }
        }
    }
    Some(at)
}

/// Collects the paths a file's non-test code writes, with the inline modules they sit in.
struct PathCollector {
    inline: Vec<String>,
    paths: Vec<(Vec<String>, Vec<String>)>,
}

impl<'a> Visit<'a> for PathCollector {
    fn visit_item(&mut self, item: &'a syn::Item) {
        if is_cfg_test(item_attrs(item)) {
            return;
        }
        match item {
            syn::Item::Use(u) => {
                if matches!(u.vis, syn::Visibility::Inherited) {
                    for (path, _) in flatten_use(&u.tree) {
                        self.paths.push((self.inline.clone(), path));
                    }
                }
            }
            syn::Item::Mod(m) => {
                self.inline.push(m.ident.to_string());
                syn::visit::visit_item_mod(self, m);
                self.inline.pop();
            }
            _ => syn::visit::visit_item(self, item),
        }
    }

    fn visit_path(&mut self, path: &'a syn::Path) {
        let segments: Vec<String> = path.segments.iter().map(|s| s.ident.to_string()).collect();
        if segments.len() > 1 {
            self.paths.push((self.inline.clone(), segments));
        }
        syn::visit::visit_path(self, path);
    }
}

/// The import edges between the files of a crate: (from, to) → one path that makes it.
fn edges(modules: &[FileModule]) -> BTreeMap<(usize, usize), String> {
    let mut out = BTreeMap::new();
    for (from, module) in modules.iter().enumerate() {
        let mut collector = PathCollector {
            inline: Vec::new(),
            paths: Vec::new(),
        };
        collector.visit_file(&module.syntax);
        for (inline, path) in collector.paths {
            let Some(absolute) = absolute(module, &inline, &path) else {
                continue;
            };
            if let Some(to) = resolve(modules, &absolute, 0) {
                if to != from {
                    out.entry((from, to)).or_insert_with(|| path.join("::"));
                }
            }
        }
    }
    out
}

/// The strongly connected components of more than one node (Tarjan's algorithm).
fn cycles<N: Ord + Clone>(edges: &BTreeSet<(N, N)>) -> Vec<Vec<N>> {
    struct Search<N> {
        next: BTreeMap<N, Vec<N>>,
        index: BTreeMap<N, usize>,
        low: BTreeMap<N, usize>,
        stack: Vec<N>,
        found: Vec<Vec<N>>,
    }
    impl<N: Ord + Clone> Search<N> {
        fn visit(&mut self, v: &N) {
            let i = self.index.len();
            self.index.insert(v.clone(), i);
            self.low.insert(v.clone(), i);
            self.stack.push(v.clone());
            for w in self.next.get(v).cloned().unwrap_or_default() {
                if !self.index.contains_key(&w) {
                    self.visit(&w);
                    let low = self.low[v].min(self.low[&w]);
                    self.low.insert(v.clone(), low);
                } else if self.stack.contains(&w) {
                    let low = self.low[v].min(self.index[&w]);
                    self.low.insert(v.clone(), low);
                }
            }
            if self.low[v] == self.index[v] {
                let mut component = Vec::new();
                while let Some(w) = self.stack.pop() {
                    let done = &w == v;
                    component.push(w);
                    if done {
                        break;
                    }
                }
                if component.len() > 1 {
                    self.found.push(component);
                }
            }
        }
    }
    let mut search = Search {
        next: BTreeMap::new(),
        index: BTreeMap::new(),
        low: BTreeMap::new(),
        stack: Vec::new(),
        found: Vec::new(),
    };
    for (a, b) in edges {
        search.next.entry(a.clone()).or_default().push(b.clone());
    }
    let nodes: Vec<N> = search.next.keys().cloned().collect();
    for v in &nodes {
        if !search.index.contains_key(v) {
            search.visit(v);
        }
    }
    search.found
}

fn relative(file: &Path) -> String {
    file.strip_prefix(env!("CARGO_MANIFEST_DIR"))
        .unwrap_or(file)
        .display()
        .to_string()
}

/// The edges `keep` selects, one line each: from file, to file, and the path that makes it.
fn edge_lines(
    modules: &[FileModule],
    edges: &BTreeMap<(usize, usize), String>,
    keep: impl Fn(usize, usize) -> bool,
) -> String {
    edges
        .iter()
        .filter(|((a, b), _)| keep(*a, *b))
        .map(|((a, b), path)| {
            format!(
                "    {} -> {} ({path})",
                relative(&modules[*a].file),
                relative(&modules[*b].file)
            )
        })
        .collect::<Vec<_>>()
        .join("\n")
}

#[test]
fn no_import_cycle_between_folders_or_files() {
    let mut problems = Vec::new();
    for root in ["lib.rs", "main.rs"] {
        let modules = crate_modules(&src().join(root));
        let edges = edges(&modules);
        let files: BTreeSet<(usize, usize)> = edges.keys().copied().collect();
        for component in cycles(&files) {
            let members: BTreeSet<usize> = component.iter().copied().collect();
            let lines = edge_lines(&modules, &edges, |a, b| {
                members.contains(&a) && members.contains(&b)
            });
            problems.push(format!("a cycle between files:\n{lines}"));
        }
        let folder = |m: &FileModule| m.path.first().cloned();
        let folders: BTreeSet<(String, String)> = edges
            .keys()
            .filter_map(|&(a, b)| Some((folder(&modules[a])?, folder(&modules[b])?)))
            .filter(|(a, b)| a != b)
            .collect();
        for component in cycles(&folders) {
            let members: BTreeSet<&String> = component.iter().collect();
            let lines = edge_lines(&modules, &edges, |a, b| {
                match (folder(&modules[a]), folder(&modules[b])) {
                    (Some(fa), Some(fb)) => {
                        fa != fb && members.contains(&fa) && members.contains(&fb)
                    }
                    _ => false,
                }
            });
            problems.push(format!("a cycle between folders {component:?}:\n{lines}"));
        }
    }
    assert!(problems.is_empty(), "{}", problems.join("\n"));
}

/// The cycle check itself, on a small crate written here: it must see a cycle through `super::`
/// and one through a `pub use`, and none where there is none.
#[test]
fn the_cycle_check_sees_cycles() {
    let dir = tempfile::tempdir().expect("a temporary directory");
    let write = |name: &str, text: &str| {
        let path = dir.path().join(name);
        std::fs::create_dir_all(path.parent().expect("a parent")).expect("a directory");
        std::fs::write(path, text).expect("written");
    };
    write("lib.rs", "mod a;\nmod b;\nmod c;\n");
    write("a/mod.rs", "mod x;\nmod y;\npub use y::Y;\npub struct A;\n");
    write("a/x.rs", "use super::Y;\npub fn f() { crate::b::g(); }\n");
    write("a/y.rs", "pub struct Y;\nfn h() { super::x::f(); }\n");
    write("b.rs", "pub fn g() { let _ = crate::a::A; }\n");
    write(
        "c.rs",
        "use crate::b::g;\n#[cfg(test)]\nmod tests { use crate::a::A; }\n",
    );
    let modules = crate_modules(&dir.path().join("lib.rs"));
    let name = |i: usize| relative(&modules[i].file).replace(&relative(dir.path()), "");
    let edges = edges(&modules);
    let files: BTreeSet<(usize, usize)> = edges.keys().copied().collect();
    let mut found: Vec<Vec<String>> = cycles(&files)
        .into_iter()
        .map(|c| {
            let mut names: Vec<String> = c.into_iter().map(name).collect();
            names.sort();
            names
        })
        .collect();
    found.sort();
    // x -> y (through a's `pub use`), y -> x; b -> a/mod.rs; x -> b; but a/mod.rs -> nothing.
    assert_eq!(
        found,
        vec![vec!["/a/x.rs".to_owned(), "/a/y.rs".to_owned()]]
    );
    assert!(
        !edges.keys().any(|&(a, _)| name(a) == "/c.rs"
            && edges.keys().any(|&(x, y)| x == a && name(y) == "/a/mod.rs")),
        "a #[cfg(test)] module's imports are not edges"
    );
}

/// The paths the map (ARCHITECTURE.md's first code block) names: each unindented entry (`src/env/`),
/// and each entry indented under it (`  mdp.rs`, `  ffi.rs, cpp/`), joined to it.
fn mapped_paths(map: &str) -> BTreeSet<String> {
    let block = map.split("```").nth(1).unwrap_or("");
    let mut named = BTreeSet::new();
    let mut folder = String::new();
    for line in block.lines() {
        let names = line.trim_start().split("  ").next().unwrap_or("");
        let indent = line.len() - line.trim_start().len();
        let entries = names
            .split(", ")
            .filter_map(|e| e.split_whitespace().next())
            .filter(|e| e.ends_with('/') || e.ends_with(".rs"));
        for entry in entries {
            match indent {
                0 => {
                    folder = entry.to_owned();
                    named.insert(entry.trim_end_matches('/').to_owned());
                }
                2 => {
                    named.insert(format!("{folder}{}", entry.trim_end_matches('/')));
                }
                _ => {}
            }
        }
    }
    named
}

#[test]
fn the_architecture_map_names_every_folder_and_only_what_exists() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let map = std::fs::read_to_string(root.join("ARCHITECTURE.md")).expect("ARCHITECTURE.md");
    let named = mapped_paths(&map);
    let mut missing = Vec::new();
    for entry in walk(&src()) {
        let rel = relative(&entry);
        let top_level_file = entry.parent() == Some(src().as_path());
        if (entry.is_dir() || top_level_file) && !named.contains(&rel) {
            missing.push(rel);
        }
    }
    let absent: Vec<&String> = named.iter().filter(|p| !root.join(p).exists()).collect();
    assert!(
        missing.is_empty() && absent.is_empty(),
        "ARCHITECTURE.md's map lacks {missing:?} and names {absent:?}, which do not exist"
    );
}

fn walk(dir: &Path) -> Vec<PathBuf> {
    let mut out = Vec::new();
    for entry in std::fs::read_dir(dir).expect("a readable directory") {
        let path = entry.expect("an entry").path();
        if path.is_dir() {
            out.extend(walk(&path));
        }
        out.push(path);
    }
    out
}

/// Whether any Rust file under `dirs` names the crate `ident` (`ident::`, `use ident`).
fn uses_crate(dirs: &[PathBuf], ident: &str) -> bool {
    let named = |text: &str| {
        text.match_indices(ident).any(|(at, _)| {
            let before = text[..at].chars().next_back();
            let after = &text[at + ident.len()..];
            !before.is_some_and(|c| c.is_alphanumeric() || c == '_')
                && (after.starts_with("::") || after.starts_with(';'))
        })
    };
    dirs.iter().any(|dir| {
        let files = if dir.is_file() {
            vec![dir.clone()]
        } else if dir.is_dir() {
            walk(dir)
        } else {
            Vec::new()
        };
        files
            .iter()
            .filter(|f| f.extension().is_some_and(|e| e == "rs"))
            .any(|f| named(&std::fs::read_to_string(f).unwrap_or_default()))
    })
}

#[test]
fn every_dependency_is_used() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let mut unused = Vec::new();
    for package in [root.to_owned(), root.join("crates/dmc")] {
        let manifest: toml::Value = std::fs::read_to_string(package.join("Cargo.toml"))
            .expect("Cargo.toml")
            .parse()
            .expect("valid TOML");
        let code = [package.join("src"), package.join("tests")];
        let tables = [
            ("dependencies", code.to_vec()),
            ("dev-dependencies", code.to_vec()),
            ("build-dependencies", vec![package.join("build.rs")]),
        ];
        for (table, dirs) in tables {
            let Some(deps) = manifest.get(table).and_then(|t| t.as_table()) else {
                continue;
            };
            for name in deps.keys() {
                if !uses_crate(&dirs, &name.replace('-', "_")) {
                    unused.push(format!("{} [{table}] {name}", relative(&package)));
                }
            }
        }
    }
    assert!(unused.is_empty(), "declared but never used: {unused:?}");
}
