//! Answers constrained to a list of choices ([`crate::ThinkRequest::answer_choices`]), in
//! each server's own form, and the readers of those forms the synthetic server uses.
//!
//! The constrained text is the whole generated answer: the lead (what the prompt does not
//! say yet of the answer line) and one choice, then the end of the sequence. When the
//! prompt already ends with the answer prefix (`Action:`), the lead is one space (none if
//! the prefix ends in whitespace); when it does not (the chat endpoint's fresh answer
//! turn), the lead is the prefix and that space.

use crate::dialect::Dialect;
use serde::{Deserialize, Serialize};
use std::fmt::Write as _;

/// The request field a dialect sends answer choices in.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ConstraintField {
    /// llama.cpp `grammar`: a GBNF grammar, `root ::= " a" | " b"` (`/completion`,
    /// `/v1/completions`, `/v1/chat/completions`).
    Grammar,
    /// vLLM `structured_outputs: {"choice": [...]}` (vLLM 0.12 removed the older
    /// `guided_choice`; docs.vllm.ai/en/latest/features/structured_outputs).
    StructuredOutputsChoice,
    /// SGLang `regex` (a top-level field of its completions and chat requests,
    /// `sglang/srt/entrypoints/openai/protocol.py`; every grammar backend reads regexes,
    /// while `ebnf` needs xgrammar or llguidance).
    Regex,
}

impl ConstraintField {
    /// The field's name in the request body.
    pub fn name(self) -> &'static str {
        match self {
            Self::Grammar => "grammar",
            Self::StructuredOutputsChoice => "structured_outputs.choice",
            Self::Regex => "regex",
        }
    }
}

impl Dialect {
    /// How the dialect constrains an answer to choices; `None` for the generic OpenAI
    /// API, which has no such field (OpenAI's `response_format` only constrains JSON).
    pub fn constraint_field(self) -> Option<ConstraintField> {
        match self {
            Self::LlamaCpp | Self::LlamaCppNative => Some(ConstraintField::Grammar),
            Self::Vllm => Some(ConstraintField::StructuredOutputsChoice),
            Self::SgLang => Some(ConstraintField::Regex),
            Self::OpenAi => None,
        }
    }
}

/// The exact answer texts for `choices` after an answer prefix that the prompt already
/// ends with (`prefix_in_prompt`) or not, in order, without duplicates.
pub(crate) fn answer_texts(
    choices: &[String],
    prefix: &str,
    prefix_in_prompt: bool,
) -> Vec<String> {
    let space = if prefix.is_empty() || prefix.ends_with(char::is_whitespace) {
        ""
    } else {
        " "
    };
    let lead = if prefix_in_prompt {
        space.to_string()
    } else {
        format!("{prefix}{space}")
    };
    let mut out: Vec<String> = Vec::with_capacity(choices.len());
    for c in choices {
        let t = format!("{lead}{c}");
        if !out.contains(&t) {
            out.push(t);
        }
    }
    out
}

/// A GBNF grammar whose language is exactly `texts`: `root ::= "a" | "b"`.
pub fn gbnf(texts: &[String]) -> String {
    let mut g = String::from("root ::=");
    for (i, t) in texts.iter().enumerate() {
        g.push_str(if i == 0 { " \"" } else { " | \"" });
        for c in t.chars() {
            match c {
                '"' => g.push_str("\\\""),
                '\\' => g.push_str("\\\\"),
                '\n' => g.push_str("\\n"),
                '\r' => g.push_str("\\r"),
                '\t' => g.push_str("\\t"),
                // GBNF literals take UTF-8 as is; other control characters (all below
                // U+00A0) as \xHH.
                c if c.is_control() => {
                    let _ = write!(g, "\\x{:02X}", c as u32);
                }
                c => g.push(c),
            }
        }
        g.push('"');
    }
    g
}

/// Characters a regex reads as syntax outside a class.
const REGEX_META: &str = "\\.^$|?*+()[]{}";

/// A regular expression that matches exactly `texts` (as a whole): `a|b`, every
/// character that is regex syntax escaped.
pub fn regex(texts: &[String]) -> String {
    let mut r = String::new();
    for (i, t) in texts.iter().enumerate() {
        if i > 0 {
            r.push('|');
        }
        for c in t.chars() {
            match c {
                '\n' => r.push_str("\\n"),
                '\r' => r.push_str("\\r"),
                '\t' => r.push_str("\\t"),
                c if c.is_control() => {
                    let _ = write!(r, "\\x{:02X}", c as u32);
                }
                c if REGEX_META.contains(c) => {
                    r.push('\\');
                    r.push(c);
                }
                c => r.push(c),
            }
        }
    }
    r
}

/// Reads a grammar of the form [`gbnf`] writes back into its texts: one rule `root`,
/// an alternation of string literals. Anything else is an error with the reason.
pub(crate) fn parse_gbnf(g: &str) -> Result<Vec<String>, String> {
    let unsupported = |why: &str| {
        Err(format!(
            "grammar: {why} (this server reads only `root ::= \"a\" | \"b\" | ...`)"
        ))
    };
    let rest = g.trim_start();
    let Some(rest) = rest.strip_prefix("root") else {
        return unsupported("no rule `root`");
    };
    let Some(rest) = rest.trim_start().strip_prefix("::=") else {
        return unsupported("`root` is not followed by `::=`");
    };
    let mut chars = rest.chars().peekable();
    let mut out = Vec::new();
    loop {
        while chars.peek().is_some_and(|c| c.is_whitespace()) {
            chars.next();
        }
        if chars.next() != Some('"') {
            return unsupported("expected a string literal");
        }
        let mut lit = String::new();
        loop {
            match chars.next() {
                None => return unsupported("unterminated string literal"),
                Some('"') => break,
                Some('\\') => match chars.next() {
                    Some('"') => lit.push('"'),
                    Some('\\') => lit.push('\\'),
                    Some('[') => lit.push('['),
                    Some(']') => lit.push(']'),
                    Some('n') => lit.push('\n'),
                    Some('r') => lit.push('\r'),
                    Some('t') => lit.push('\t'),
                    Some(k @ ('x' | 'u' | 'U')) => {
                        let n = match k {
                            'x' => 2,
                            'u' => 4,
                            _ => 8,
                        };
                        let hex: String = (0..n).filter_map(|_| chars.next()).collect();
                        match u32::from_str_radix(&hex, 16).ok().and_then(char::from_u32) {
                            Some(c) if hex.len() == n => lit.push(c),
                            _ => return unsupported("bad escape in a string literal"),
                        }
                    }
                    _ => return unsupported("bad escape in a string literal"),
                },
                Some(c) => lit.push(c),
            }
        }
        out.push(lit);
        while chars.peek().is_some_and(|c| c.is_whitespace()) {
            chars.next();
        }
        match chars.next() {
            None => return Ok(out),
            Some('|') => {}
            Some(_) => return unsupported("expected `|` or the end of the grammar"),
        }
    }
}

/// Reads a regex of the form [`regex`] writes back into its texts: an alternation of
/// literals with escaped syntax characters.
pub(crate) fn parse_regex(r: &str) -> Result<Vec<String>, String> {
    let unsupported = |why: String| {
        Err(format!(
            "regex: {why} (this server reads only alternations of literals, `a|b|...`)"
        ))
    };
    let mut out = vec![String::new()];
    let mut chars = r.chars();
    while let Some(c) = chars.next() {
        let cur = out.last_mut().expect("one alternative at least");
        match c {
            '|' => out.push(String::new()),
            '\\' => match chars.next() {
                Some('n') => cur.push('\n'),
                Some('r') => cur.push('\r'),
                Some('t') => cur.push('\t'),
                Some('x') => {
                    let hex: String = chars.by_ref().take(2).collect();
                    match u32::from_str_radix(&hex, 16).ok().and_then(char::from_u32) {
                        Some(c) if hex.len() == 2 => cur.push(c),
                        _ => return unsupported(format!("bad escape \\x{hex}")),
                    }
                }
                Some(c) if REGEX_META.contains(c) || c == '-' || c == '/' => cur.push(c),
                Some(c) => return unsupported(format!("escape \\{c} is not a literal")),
                None => return unsupported("trailing backslash".into()),
            },
            c if REGEX_META.contains(c) => {
                return unsupported(format!("`{c}` is regex syntax"));
            }
            c => cur.push(c),
        }
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn v(xs: &[&str]) -> Vec<String> {
        xs.iter().map(|s| s.to_string()).collect()
    }

    #[test]
    fn the_lead_depends_on_whether_the_prompt_opened_the_answer() {
        let c = v(&[
            "move(robot1, table1)",
            "pick(robot1, lettuce1)",
            "move(robot1, table1)",
        ]);
        assert_eq!(
            answer_texts(&c, "Action:", true),
            v(&[" move(robot1, table1)", " pick(robot1, lettuce1)"])
        );
        assert_eq!(
            answer_texts(&c, "Action:", false)[0],
            "Action: move(robot1, table1)"
        );
        assert_eq!(
            answer_texts(&c, "Action: ", true)[0],
            "move(robot1, table1)"
        );
        assert_eq!(answer_texts(&c, "", false)[0], "move(robot1, table1)");
    }

    #[test]
    fn grammars_and_regexes_round_trip_awkward_texts() {
        let texts = v(&[
            " move(robot1, table1)",
            "say \"hi\" \\ back\\slash",
            "tab\there\nnewline\r",
            "bell\u{7}",
            "ünïcode [x] {y} a|b ^$ .*+?",
            "",
        ]);
        let g = gbnf(&texts);
        assert!(
            g.starts_with("root ::= \" move(robot1, table1)\" | \"say \\\"hi\\\""),
            "{g}"
        );
        assert!(g.contains("\\x07"), "{g}");
        assert!(!g.contains('\n'), "one line: {g}");
        assert_eq!(parse_gbnf(&g).unwrap(), texts);
        let r = regex(&texts);
        assert!(r.starts_with(" move\\(robot1, table1\\)|say"), "{r}");
        assert_eq!(parse_regex(&r).unwrap(), texts);
    }

    #[test]
    fn other_grammars_and_regexes_are_refused_with_the_reason() {
        for bad in [
            "",
            "start ::= \"a\"",
            "root ::= [a-z]+",
            "root ::= \"a\" \"b\"",
            "root ::= \"a",
            "root ::= \"a\\q\"",
            "root ::= \"a\" |",
        ] {
            let e = parse_gbnf(bad).unwrap_err();
            assert!(e.starts_with("grammar: "), "{bad}: {e}");
        }
        for bad in ["a.*", "(a|b)", "a\\d", "a\\"] {
            let e = parse_regex(bad).unwrap_err();
            assert!(e.starts_with("regex: "), "{bad}: {e}");
        }
        // Whitespace and line breaks between the alternatives are allowed.
        assert_eq!(
            parse_gbnf("root ::=\n  \"a\"\n| \"b\"\n").unwrap(),
            v(&["a", "b"])
        );
    }

    #[test]
    fn each_dialect_names_its_field() {
        assert_eq!(
            Dialect::LlamaCpp.constraint_field(),
            Some(ConstraintField::Grammar)
        );
        assert_eq!(
            Dialect::LlamaCppNative.constraint_field(),
            Some(ConstraintField::Grammar)
        );
        assert_eq!(
            Dialect::Vllm.constraint_field(),
            Some(ConstraintField::StructuredOutputsChoice)
        );
        assert_eq!(
            Dialect::SgLang.constraint_field(),
            Some(ConstraintField::Regex)
        );
        assert_eq!(Dialect::OpenAi.constraint_field(), None);
    }
}
