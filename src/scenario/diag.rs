//! Diagnostics for scenario files: every error names the file, line and column, the key, and
//! what was expected.

use std::fmt;
use std::path::{Path, PathBuf};

use toml::de::{DeTable, DeValue};

/// A bad scenario: parse error, wrong type, unknown key, or a failed semantic check.
/// Always reported with exit code 2; nothing is written.
#[derive(Debug, Clone, PartialEq)]
pub struct ScenarioError {
    /// The scenario file.
    pub file: PathBuf,
    /// 1-based line and column of the offending key or value, when known.
    pub location: Option<(usize, usize)>,
    /// Dotted key path (`network.loss`), when known.
    pub key: Option<String>,
    /// What is wrong and what was expected.
    pub message: String,
    /// The offending source line, for display.
    pub source_line: Option<String>,
}

impl std::error::Error for ScenarioError {}

impl fmt::Display for ScenarioError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}", self.file.display())?;
        if let Some((l, c)) = self.location {
            write!(f, ":{l}:{c}")?;
        }
        write!(f, ": error: ")?;
        if let Some(k) = &self.key {
            write!(f, "`{k}`: ")?;
        }
        write!(f, "{}", self.message)?;
        if let (Some(src), Some((l, c))) = (&self.source_line, self.location) {
            let gutter = l.to_string().len();
            let (shown, caret) = excerpt(src, c);
            write!(
                f,
                "\n {:gutter$} |\n {l} | {shown}\n {:gutter$} | {:>caret$}",
                "", "", "^"
            )?;
        }
        Ok(())
    }
}

/// Characters of a source line shown on each side of the error column.
const EXCERPT_HALF: usize = 60;

/// The part of `line` shown under an error at 1-based column `col`, and the caret's column in
/// it: the whole line if it is short, else a window of [`EXCERPT_HALF`] characters either
/// side with `...` where it is cut (a minified or generated line can be megabytes long, and a
/// format width must stay small).
fn excerpt(line: &str, col: usize) -> (String, usize) {
    let n = line.chars().count();
    if n <= 2 * EXCERPT_HALF {
        return (line.to_string(), col.clamp(1, n + 1));
    }
    let col = col.clamp(1, n + 1);
    let start = col.saturating_sub(EXCERPT_HALF + 1);
    let end = (col + EXCERPT_HALF).min(n);
    let mut shown = String::new();
    let mut caret = col - start;
    if start > 0 {
        shown.push_str("...");
        caret += 3;
    }
    shown.extend(line.chars().skip(start).take(end - start));
    if end < n {
        shown.push_str("...");
    }
    (shown, caret)
}

/// 1-based (line, column) of a byte offset.
pub fn line_col(text: &str, offset: usize) -> (usize, usize) {
    let offset = offset.min(text.len());
    let before = &text[..offset];
    let line = before.matches('\n').count() + 1;
    let col = before.rsplit('\n').next().map_or(0, |s| s.chars().count()) + 1;
    (line, col)
}

/// Builds errors located in one scenario text.
#[derive(Clone, Copy)]
pub struct Source<'a> {
    /// The file name to report.
    pub file: &'a Path,
    /// The scenario text the offsets refer to.
    pub text: &'a str,
}

impl<'a> Source<'a> {
    /// An error at a byte offset (or unlocated).
    pub fn error_at(
        &self,
        offset: Option<usize>,
        key: Option<String>,
        message: String,
    ) -> ScenarioError {
        let location = offset.map(|o| line_col(self.text, o));
        let source_line =
            location.and_then(|(l, _)| self.text.lines().nth(l - 1).map(str::to_string));
        ScenarioError {
            file: self.file.to_path_buf(),
            location,
            key,
            message,
            source_line,
        }
    }

    /// An error about the value at a dotted key path, located if the key is in the text.
    ///
    /// A key that is not in the text (a default) is located at its closest ancestor that is.
    pub fn error_key(&self, path: &str, message: impl Into<String>) -> ScenarioError {
        let mut p = path;
        let offset = loop {
            if let Some(o) = locate(self.text, p) {
                break Some(o);
            }
            match p.rsplit_once('.') {
                Some((head, _)) => p = head,
                None => break None,
            }
        };
        self.error_at(offset, Some(path.to_string()), message.into())
    }

    /// Turns a `toml` deserialisation error into a located one, with "did you mean" for
    /// unknown keys and unknown variants.
    ///
    /// toml locates most errors at the offending key or value. Errors raised inside an
    /// internally tagged enum (`[network] model = ...`, `[sampling] policy = ...`,
    /// `[[trajectory]] kind = ...`) or a `try_from` conversion only carry the span of the whole
    /// table; for those the message itself is used to find the key inside that table: the
    /// unknown field's name, the unknown variant's or rejected string's value, the rejected
    /// number. A missing field is reported at its table with the field's full key. Syntax
    /// errors (the document does not parse) take the key from the text of the error line.
    pub fn from_toml(&self, e: &toml::de::Error) -> ScenarioError {
        let mut offset = e.span().map(|s| s.start);
        let mut msg = e.message().trim().to_string();
        if let Some(s) = suggest_for_unknown_field(&msg) {
            msg.push_str(&format!("; did you mean `{s}`?"));
        }
        let key = match entries(self.text) {
            None => offset.and_then(|o| key_from_line(self.text, o)),
            Some(es) => {
                let base = offset.and_then(|o| innermost(&es, skip_brackets(self.text, o)));
                match refine(&es, base, &msg) {
                    Some(Refined::At(i)) => {
                        offset = Some(es[i].start());
                        Some(es[i].dotted())
                    }
                    Some(Refined::Missing(field)) => Some(match base {
                        Some(b) => format!("{}.{field}", es[b].dotted()),
                        None => field,
                    }),
                    None => base.map(|b| es[b].dotted()),
                }
            }
        };
        self.error_at(offset, key, msg)
    }
}

/// One key or array element of a parsed document, in document order.
struct Entry {
    /// Path from the root (array elements by index).
    path: Vec<String>,
    /// Span of the key (absent for array elements).
    key: Option<std::ops::Range<usize>>,
    /// Span of the value.
    value: std::ops::Range<usize>,
    /// What the value is, for matching messages.
    leaf: Leaf,
}

enum Leaf {
    Str(String),
    Num(f64),
    Bool(bool),
    Container,
    Other,
}

impl Entry {
    fn start(&self) -> usize {
        self.key.as_ref().map_or(self.value.start, |k| k.start)
    }
    fn end(&self) -> usize {
        self.key
            .as_ref()
            .map_or(self.value.end, |k| k.end.max(self.value.end))
    }
    fn dotted(&self) -> String {
        self.path.join(".")
    }
}

/// Every key and array element of `text`, or `None` if it does not parse.
fn entries(text: &str) -> Option<Vec<Entry>> {
    let doc = DeTable::parse(text).ok()?;
    fn leaf(v: &DeValue) -> Leaf {
        match v {
            DeValue::String(s) => Leaf::Str(s.to_string()),
            DeValue::Integer(i) => i64::from_str_radix(&i.as_str().replace('_', ""), i.radix())
                .map_or(Leaf::Other, |x| Leaf::Num(x as f64)),
            DeValue::Float(x) => x
                .as_str()
                .replace('_', "")
                .parse()
                .map_or(Leaf::Other, Leaf::Num),
            DeValue::Boolean(b) => Leaf::Bool(*b),
            DeValue::Table(_) | DeValue::Array(_) => Leaf::Container,
            _ => Leaf::Other,
        }
    }
    fn value(v: &toml::Spanned<DeValue>, path: &mut Vec<String>, out: &mut Vec<Entry>) {
        match v.get_ref() {
            DeValue::Table(t) => table(t, path, out),
            DeValue::Array(a) => {
                for (i, el) in a.iter().enumerate() {
                    path.push(i.to_string());
                    out.push(Entry {
                        path: path.clone(),
                        key: None,
                        value: el.span(),
                        leaf: leaf(el.get_ref()),
                    });
                    value(el, path, out);
                    path.pop();
                }
            }
            _ => {}
        }
    }
    fn table(t: &DeTable, path: &mut Vec<String>, out: &mut Vec<Entry>) {
        for (k, v) in t.iter() {
            path.push(k.get_ref().to_string());
            out.push(Entry {
                path: path.clone(),
                key: Some(k.span()),
                value: v.span(),
                leaf: leaf(v.get_ref()),
            });
            value(v, path, out);
            path.pop();
        }
    }
    let mut out = Vec::new();
    table(doc.get_ref(), &mut Vec::new(), &mut out);
    Some(out)
}

/// The deepest entry whose key or value covers `offset`.
fn innermost(es: &[Entry], offset: usize) -> Option<usize> {
    es.iter()
        .enumerate()
        .filter(|(_, e)| {
            e.key.as_ref().is_some_and(|k| k.contains(&offset))
                || e.value.contains(&offset)
                || (offset >= e.start() && offset < e.end())
        })
        .max_by_key(|(i, e)| (e.path.len(), *i))
        .map(|(i, _)| i)
}

/// Moves an offset that points at a `[table]` header's brackets onto its name.
fn skip_brackets(text: &str, offset: usize) -> usize {
    let rest = text.get(offset..).unwrap_or("");
    offset + rest.len() - rest.trim_start_matches(['[', ' ', '\t']).len()
}

enum Refined {
    /// The error is about this entry.
    At(usize),
    /// A required field of the base table is absent.
    Missing(String),
}

/// Finds what a whole-table error is about, from its message (see [`Source::from_toml`]).
fn refine(es: &[Entry], base: Option<usize>, msg: &str) -> Option<Refined> {
    // A precise location (a scalar) needs no refinement.
    if let Some(b) = base
        && !matches!(es[b].leaf, Leaf::Container)
    {
        return None;
    }
    let within = |e: &Entry| match base {
        Some(b) => e.path.len() > es[b].path.len() && e.path.starts_with(&es[b].path),
        None => true,
    };
    let quoted = |open: &str, close: char| -> Option<String> {
        let rest = &msg[msg.find(open)? + open.len()..];
        Some(rest[..rest.find(close)?].to_string())
    };
    if let Some(f) = quoted("missing field `", '`') {
        return Some(Refined::Missing(f));
    }
    let find = |pred: &dyn Fn(&Entry) -> bool| {
        es.iter()
            .position(|e| within(e) && pred(e))
            .map(Refined::At)
    };
    if let Some(f) = quoted("unknown field `", '`') {
        return find(&|e| e.key.is_some() && e.path.last() == Some(&f));
    }
    if let Some(v) = quoted("unknown variant `", '`') {
        return find(&|e| matches!(&e.leaf, Leaf::Str(s) if *s == v));
    }
    for open in ["floating point `", "integer `"] {
        if let Some(x) = quoted(open, '`').and_then(|x| x.parse::<f64>().ok()) {
            return find(&|e| matches!(e.leaf, Leaf::Num(y) if y == x));
        }
    }
    if let Some(b) = quoted("boolean `", '`').and_then(|x| x.parse::<bool>().ok()) {
        return find(&|e| matches!(e.leaf, Leaf::Bool(y) if y == b));
    }
    // `invalid duration "100": ...`, `invalid type: string "one", expected ...`: the rejected
    // string comes before any example in the "expected" part.
    let head = msg.split(", expected").next().unwrap_or(msg);
    let rest = &head[head.find('"')? + 1..];
    let v = &rest[..rest.find('"')?];
    find(&|e| matches!(&e.leaf, Leaf::Str(s) if s == v))
}

/// For a document that does not parse: the dotted key of the `key = value` line (or the
/// `[table]` header) at `offset`, from the text alone.
fn key_from_line(text: &str, offset: usize) -> Option<String> {
    let (line, _) = line_col(text, offset);
    let mut table = String::new();
    let mut counts: std::collections::BTreeMap<String, usize> = Default::default();
    let bare = |s: &str| {
        s.trim()
            .split('.')
            .map(|p| p.trim().trim_matches('"').to_string())
            .collect::<Vec<_>>()
            .join(".")
    };
    for (i, l) in text.lines().enumerate().take(line) {
        let t = l.trim();
        let here = i + 1 == line;
        if let Some(h) = t.strip_prefix("[[").and_then(|r| r.split_once("]]")) {
            let name = bare(h.0);
            let n = counts.entry(name.clone()).or_insert(0);
            *n += 1;
            table = format!("{name}.{}", *n - 1);
            if here {
                return Some(name);
            }
        } else if let Some(h) = t.strip_prefix('[').and_then(|r| r.split_once(']')) {
            table = bare(h.0);
            if here {
                return Some(table);
            }
        } else if here {
            let (k, _) = t.split_once('=')?;
            let k = bare(k);
            if k.is_empty() || k.contains(char::is_whitespace) || k.starts_with('#') {
                return None;
            }
            return Some(if table.is_empty() {
                k
            } else {
                format!("{table}.{k}")
            });
        }
    }
    None
}

/// Byte offset of the key at a dotted path (array elements as numbers:
/// `network.nodes.1.name`; an element of an array of tables is located at its first key).
pub fn locate(text: &str, path: &str) -> Option<usize> {
    let es = entries(text)?;
    let i = es.iter().position(|e| e.dotted() == path)?;
    let e = &es[i];
    if e.key.is_some() || !e.value.is_empty() {
        return Some(e.start());
    }
    es[i + 1..]
        .iter()
        .find(|c| c.path.starts_with(&e.path))
        .map(Entry::start)
}

/// For serde's "unknown field `x`, expected one of `a`, `b`" messages: the closest expected
/// name by edit distance, if it is close enough to be a likely typo.
pub fn suggest_for_unknown_field(msg: &str) -> Option<String> {
    let rest = msg
        .strip_prefix("unknown field `")
        .or_else(|| msg.strip_prefix("unknown variant `"))?;
    let (bad, tail) = rest.split_once('`')?;
    let expected: Vec<&str> = tail.split('`').skip(1).step_by(2).collect();
    closest(bad, &expected)
}

/// The closest candidate to `bad` (Levenshtein distance at most a third of its length rounded
/// up, min 2: `sampler` -> `sampling` is 3 edits of 7 characters).
pub fn closest(bad: &str, candidates: &[&str]) -> Option<String> {
    let limit = bad.chars().count().div_ceil(3).max(2);
    candidates
        .iter()
        .map(|c| (levenshtein(bad, c), *c))
        .filter(|(d, _)| *d <= limit)
        .min()
        .map(|(_, c)| c.to_string())
}

fn levenshtein(a: &str, b: &str) -> usize {
    let a: Vec<char> = a.chars().collect();
    let b: Vec<char> = b.chars().collect();
    let mut prev: Vec<usize> = (0..=b.len()).collect();
    for (i, ca) in a.iter().enumerate() {
        let mut cur = vec![i + 1; b.len() + 1];
        for (j, cb) in b.iter().enumerate() {
            let sub = prev[j] + usize::from(ca != cb);
            cur[j + 1] = sub.min(prev[j + 1] + 1).min(cur[j] + 1);
        }
        prev = cur;
    }
    prev[b.len()]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_error_far_along_a_long_line_shows_a_window_around_its_column() {
        // A column beyond 65535 would panic as a format width: Display must print a window.
        let line = format!("x = [{}]", "1, ".repeat(40_000));
        let e = ScenarioError {
            file: "f.toml".into(),
            location: Some((1, 100_000)),
            key: Some("x".into()),
            message: "bad".into(),
            source_line: Some(line.clone()),
        };
        let text = e.to_string();
        let lines: Vec<&str> = text.lines().collect();
        assert_eq!(lines[0], "f.toml:1:100000: error: `x`: bad");
        let shown = lines[2].split_once("| ").unwrap().1;
        let caret = lines[3].split_once("| ").unwrap().1;
        assert!(
            shown.starts_with("...") && shown.ends_with("..."),
            "{shown}"
        );
        assert_eq!(shown.chars().count(), 3 + 2 * EXCERPT_HALF + 1 + 3);
        // The caret sits under the character at column 100000 of the line.
        let at = caret.chars().count();
        assert_eq!(caret.trim_start(), "^");
        assert_eq!(
            shown.chars().nth(at - 1),
            line.chars().nth(100_000 - 1),
            "{shown}\n{caret}"
        );
        assert_eq!(at, 3 + EXCERPT_HALF + 1);
        // A short line is shown whole.
        assert_eq!(excerpt("ab = 1", 6), ("ab = 1".to_string(), 6));
    }

    #[test]
    fn locates_keys_and_suggests() {
        let text = "[simulation]\nduration = \"1 s\"\n\n[network]\nloss = 1.5\n";
        let off = locate(text, "network.loss").unwrap();
        assert_eq!(line_col(text, off), (5, 1));
        let msg = "unknown field `durration`, expected one of `duration`, `seed`, `kind`";
        assert_eq!(suggest_for_unknown_field(msg).as_deref(), Some("duration"));
        assert_eq!(closest("zzzzzz", &["duration"]), None);
    }
}
