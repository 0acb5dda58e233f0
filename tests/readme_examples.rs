//! The docs' examples are tests: every ```console block of README.md and
//! docs/USER_GUIDE.md is run, command by command, and what it prints is compared with what
//! the doc shows. A doc that drifts from the program fails here.
//!
//! The fence convention (trycmd's, without its dependency):
//! - ```console — an example that runs. `$ CMD` is a command (a line ending in `\` goes on
//!   on the next); the lines after it, up to the next `$ ` or the fence, are its stdout.
//!   `? N` right after a command says it exits with N (default 0); its stderr is then
//!   compared too, after the stdout.
//! - In the shown output `[..]` matches any text within a line (times, machine details) and
//!   a line `...` any number of lines (a table cut short).
//! - ```console,ignore — shown, not run (a command that takes over ~15 s, or needs what CI
//!   lacks); the doc says so beside the block. ```sh blocks are instructions, not run.
//!
//! Each doc's blocks run in order in one fresh folder holding a copy of `data/` and
//! `examples/` (and `src/`, which the guide greps), with the built `pulsefit` first on
//! PATH and HOME pointing into the folder (so a step such as the completions' `mkdir -p ~/...` is tried as on a fresh machine).
//!
//! `PULSEFIT_DOC_BLESS=1 cargo test --release --test readme_examples` rewrites the docs'
//! shown outputs with what the commands print now, keeping the `[..]` and `...` masks where
//! they still match.

use std::path::{Path, PathBuf};
use std::process::Command;

const DOCS: &[&str] = &["README.md", "docs/USER_GUIDE.md"];

/// One `$ ` command of a block: where it is in the doc and what it shows.
struct Example {
    /// 0-based line of the `$ `.
    line: usize,
    cmd: String,
    code: i32,
    /// Lines of the doc holding the shown output: `out_start..out_end`.
    out_start: usize,
    out_end: usize,
}

/// The runnable examples of a doc, in order.
fn examples(lines: &[&str]) -> Vec<Example> {
    let mut v = Vec::new();
    let mut i = 0;
    while i < lines.len() {
        let fence = lines[i].trim_end();
        if !fence.starts_with("```") {
            i += 1;
            continue;
        }
        let info = fence.trim_start_matches('`').trim();
        let end = (i + 1..lines.len())
            .find(|&k| lines[k].trim_end() == "```")
            .unwrap_or_else(|| panic!("line {}: unclosed fence", i + 1));
        if info == "console" {
            let mut k = i + 1;
            while k < end {
                if !lines[k].starts_with("$ ") {
                    assert!(
                        lines[k].trim().is_empty(),
                        "line {}: output before the first `$ ` of a console block",
                        k + 1
                    );
                    k += 1;
                    continue;
                }
                let line = k;
                let mut cmd = lines[k][2..].to_string();
                while cmd.ends_with('\\') && k + 1 < end {
                    k += 1;
                    cmd.push('\n');
                    cmd.push_str(lines[k]);
                }
                k += 1;
                let mut code = 0;
                if k < end {
                    if let Some(c) = lines[k].strip_prefix("? ") {
                        code = c.trim().parse().expect("`? N`: an exit code");
                        k += 1;
                    }
                }
                let out_start = k;
                while k < end && !lines[k].starts_with("$ ") {
                    k += 1;
                }
                v.push(Example {
                    line,
                    cmd,
                    code,
                    out_start,
                    out_end: k,
                });
            }
        }
        i = end + 1;
    }
    v
}

/// Whether a shown line matches a printed one: `[..]` is any text within the line.
fn line_matches(shown: &str, got: &str) -> bool {
    let (shown, got) = (shown.trim_end(), got.trim_end());
    let parts: Vec<&str> = shown.split("[..]").collect();
    if parts.len() == 1 {
        return shown == got;
    }
    let (first, last) = (parts[0], parts[parts.len() - 1]);
    if !got.starts_with(first) || got.len() < first.len() + last.len() || !got.ends_with(last) {
        return false;
    }
    // leftmost match of each middle piece is enough for `*`-style wildcards
    let mut rest = &got[first.len()..got.len() - last.len()];
    for p in &parts[1..parts.len() - 1] {
        match rest.find(p) {
            Some(at) => rest = &rest[at + p.len()..],
            None => return false,
        }
    }
    true
}

/// Align the shown lines with the printed ones (`...` absorbs any run of lines): the edit
/// cost (0 = the doc holds) and the shown text rewritten to the printed one, keeping every
/// shown line that still matches (its masks with it).
fn align(shown: &[String], got: &[String]) -> (usize, Vec<String>) {
    let (n, m) = (shown.len(), got.len());
    let dots = |i: usize| shown[i].trim() == "...";
    // cost[i][j]: shown[i..] against got[j..]
    let mut cost = vec![vec![0usize; m + 1]; n + 1];
    for i in (0..=n).rev() {
        for j in (0..=m).rev() {
            if i == n && j == m {
                continue;
            }
            let mut c = usize::MAX;
            if i < n && dots(i) {
                c = c.min(cost[i + 1][j]);
                if j < m {
                    c = c.min(cost[i][j + 1]);
                }
            }
            if i < n && j < m && !dots(i) && line_matches(&shown[i], &got[j]) {
                c = c.min(cost[i + 1][j + 1]);
            }
            // a changed line: one difference, and blessing takes the new one in its place
            // (else a `...` after it could absorb the new line and blessing drop it)
            if i < n && j < m && !dots(i) {
                c = c.min(1 + cost[i + 1][j + 1]);
            }
            if i < n {
                c = c.min(1 + cost[i + 1][j]);
            }
            if j < m {
                c = c.min(1 + cost[i][j + 1]);
            }
            cost[i][j] = c;
        }
    }
    let mut out = Vec::new();
    let (mut i, mut j) = (0, 0);
    while i < n || j < m {
        let here = cost[i][j];
        if i < n
            && j < m
            && !dots(i)
            && line_matches(&shown[i], &got[j])
            && cost[i + 1][j + 1] == here
        {
            out.push(shown[i].clone());
            i += 1;
            j += 1;
        } else if i < n && j < m && !dots(i) && 1 + cost[i + 1][j + 1] == here {
            out.push(got[j].clone());
            i += 1;
            j += 1;
        } else if i < n && dots(i) && j < m && cost[i][j + 1] == here {
            j += 1;
        } else if i < n && dots(i) && cost[i + 1][j] == here {
            out.push(shown[i].clone());
            i += 1;
        } else if j < m && 1 + cost[i][j + 1] == here {
            out.push(got[j].clone());
            j += 1;
        } else {
            i += 1;
        }
    }
    (cost[0][0], out)
}

fn copy_dir(from: &Path, to: &Path) {
    std::fs::create_dir_all(to).unwrap();
    for e in std::fs::read_dir(from).unwrap() {
        let e = e.unwrap();
        let p = e.path();
        if p.is_dir() {
            copy_dir(&p, &to.join(e.file_name()));
        } else {
            std::fs::copy(&p, to.join(e.file_name())).unwrap();
        }
    }
}

/// A clean folder for one doc: copies of data/ and examples/, a HOME of its own.
fn workdir(root: &Path) -> tempfile::TempDir {
    let d = tempfile::tempdir().unwrap();
    copy_dir(&root.join("data"), &d.path().join("data"));
    copy_dir(&root.join("examples"), &d.path().join("examples"));
    // the user guide greps the sources for a catalog name
    copy_dir(&root.join("src"), &d.path().join("src"));
    std::fs::create_dir(d.path().join("home")).unwrap();
    d
}

fn run(cmd: &str, dir: &Path) -> (i32, String, String) {
    let bin = PathBuf::from(env!("CARGO_BIN_EXE_pulsefit"));
    let path = std::env::join_paths(std::iter::once(bin.parent().unwrap().to_path_buf()).chain(
        std::env::split_paths(&std::env::var_os("PATH").unwrap_or_default()),
    ))
    .unwrap();
    let o = Command::new("sh")
        .arg("-c")
        .arg(cmd)
        .current_dir(dir)
        .env("PATH", path)
        .env("HOME", dir.join("home"))
        .env_remove("PULSEFIT_TRACE")
        .output()
        .expect("run sh");
    (
        o.status.code().unwrap_or(-1),
        String::from_utf8_lossy(&o.stdout).into_owned(),
        String::from_utf8_lossy(&o.stderr).into_owned(),
    )
}

fn lines_of(s: &str) -> Vec<String> {
    s.lines().map(|l| l.trim_end().to_string()).collect()
}

/// Run one doc's examples; the failures (doc drifts) as text, and the doc rewritten with
/// the printed outputs.
fn check_doc(root: &Path, doc: &str) -> (Vec<String>, String, usize) {
    let text = std::fs::read_to_string(root.join(doc)).unwrap();
    let lines: Vec<&str> = text.lines().collect();
    let ex = examples(&lines);
    let work = workdir(root);
    let mut failures = Vec::new();
    let mut new_lines: Vec<String> = Vec::new();
    let mut at = 0;
    for e in &ex {
        let (code, out, err) = run(&e.cmd, work.path());
        let mut got = lines_of(&out);
        if e.code != 0 {
            got.extend(lines_of(&err));
        }
        let shown: Vec<String> = lines[e.out_start..e.out_end]
            .iter()
            .map(|l| l.trim_end().to_string())
            .collect();
        // trailing blank lines of a shown output belong to the block's layout
        let blank_tail = shown.iter().rev().take_while(|l| l.is_empty()).count();
        let shown_body = &shown[..shown.len() - blank_tail];
        while got.last().is_some_and(|l| l.is_empty()) {
            got.pop();
        }
        let (cost, merged) = align(shown_body, &got);
        if code != e.code {
            failures.push(format!(
                "{doc}:{}: `{}` exited {code}, the doc says {}\nstderr:\n{err}",
                e.line + 1,
                e.cmd,
                e.code
            ));
        } else if cost > 0 {
            failures.push(format!(
                "{doc}:{}: `{}` prints other than the doc shows ({cost} line(s) differ)\n\
                 --- shown\n{}\n--- printed\n{}\n--- stderr\n{err}",
                e.line + 1,
                e.cmd,
                shown_body.join("\n"),
                got.join("\n")
            ));
        }
        new_lines.extend(lines[at..e.out_start].iter().map(|l| l.to_string()));
        new_lines.extend(merged);
        new_lines.extend(std::iter::repeat(String::new()).take(blank_tail));
        at = e.out_end;
    }
    new_lines.extend(lines[at..].iter().map(|l| l.to_string()));
    let mut blessed = new_lines.join("\n");
    if text.ends_with('\n') {
        blessed.push('\n');
    }
    (failures, blessed, ex.len())
}

/// Every runnable example of README.md and docs/USER_GUIDE.md prints what the doc shows.
#[test]
fn docs_examples_print_what_the_docs_show() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let bless = std::env::var("PULSEFIT_DOC_BLESS").is_ok_and(|v| v == "1");
    let mut all = Vec::new();
    let mut total = 0;
    for doc in DOCS {
        let (failures, blessed, n) = check_doc(root, doc);
        total += n;
        if bless && !failures.is_empty() {
            std::fs::write(root.join(doc), blessed).unwrap();
            eprintln!("{doc}: blessed {} example(s)", failures.len());
        } else {
            all.extend(failures);
        }
    }
    assert!(
        total >= 10,
        "only {total} runnable examples found in {DOCS:?}"
    );
    assert!(
        all.is_empty(),
        "{} doc example(s) drifted (PULSEFIT_DOC_BLESS=1 rewrites the docs):\n\n{}",
        all.len(),
        all.join("\n\n")
    );
}

/// The matcher itself: masks match what they stand for, and only that.
#[test]
fn masks_match_only_what_they_stand_for() {
    assert!(line_matches("fit: done in [..] s", "fit: done in 0.9 s"));
    assert!(line_matches("a [..] b [..] c", "a 1 b 2 c"));
    assert!(!line_matches("a [..] b [..] c", "a 1 c 2 b"));
    assert!(!line_matches("rel error 0.378 %", "rel error 0.379 %"));
    assert!(!line_matches("ab[..]ba", "aba"));
    let s = |v: &[&str]| v.iter().map(|x| x.to_string()).collect::<Vec<_>>();
    // `...` absorbs any run of lines, the rest must match in order
    let shown = s(&["head", "...", "tail [..]"]);
    assert_eq!(align(&shown, &s(&["head", "x", "y", "tail 3"])).0, 0);
    assert_eq!(align(&shown, &s(&["head", "tail 3"])).0, 0);
    assert!(align(&shown, &s(&["head", "x", "tall 3"])).0 > 0);
    // blessing keeps the masked lines that still match and takes the new ones
    let (cost, merged) = align(
        &s(&["J = [..]", "value 1", "end"]),
        &s(&["J = 5", "value 2", "end"]),
    );
    assert_eq!(cost, 1);
    assert_eq!(merged, s(&["J = [..]", "value 2", "end"]));
    // a changed line before a `...` is replaced, not dropped into the `...`
    let (cost, merged) = align(
        &s(&["head", "J 12 iterations", "..."]),
        &s(&["head", "J 11 iterations", "x"]),
    );
    assert_eq!((cost, merged), (1, s(&["head", "J 11 iterations", "..."])));
    // a `...` absorbs what is new next to it
    let (cost, merged) = align(&s(&["J = [..]", "..."]), &s(&["J = 5", "value 2", "z"]));
    assert_eq!((cost, merged), (0, s(&["J = [..]", "..."])));
    // examples: commands, continuation, exit codes, ignored fences
    let doc = "```console\n$ a \\\n  b\nout1\n$ c\n? 2\nerr\n```\n```console,ignore\n$ d\n```\n";
    let lines: Vec<&str> = doc.lines().collect();
    let ex = examples(&lines);
    assert_eq!(ex.len(), 2);
    assert_eq!(ex[0].cmd, "a \\\n  b");
    assert_eq!((ex[0].out_start, ex[0].out_end), (3, 4));
    assert_eq!((ex[1].code, ex[1].out_start, ex[1].out_end), (2, 6, 7));
}
