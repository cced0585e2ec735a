//! Chat templates: the bridge talks to the raw completions endpoint, so it applies the
//! model's chat template itself and opens the thinking block in the prompt.

use serde::{Deserialize, Serialize};

/// The delimiters of a thinking block and the sentence used to close a thought early.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct Delimiters {
    /// Opens the thinking block (`<think>`).
    pub think_start: String,
    /// Closes the thinking block (`</think>`).
    pub think_end: String,
    /// Appended to a thought that was cut (hard budget or deadline) before `think_end`.
    /// Default: Qwen3's documented early-stopping sentence.
    pub early_stop: String,
}

/// Qwen3's documented early-stopping sentence for a truncated thought.
pub const QWEN3_EARLY_STOP: &str = "\n\nConsidering the limited time by the user, I have to give the solution based on the thinking directly now.\n";

impl Default for Delimiters {
    fn default() -> Self {
        Self {
            think_start: "<think>".into(),
            think_end: "</think>".into(),
            early_stop: QWEN3_EARLY_STOP.into(),
        }
    }
}

/// A chat template.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Template {
    /// ChatML as Qwen3 uses it; the assistant turn opens with `<think>\n`.
    ChatMl,
    /// DeepSeek-R1 style (`<｜User｜>...<｜Assistant｜><think>\n`).
    DeepSeek,
    /// No chat markup and no thinking block: a non-thinking baseline (IO / ReAct).
    Plain,
}

impl Template {
    /// Parses `chatml` / `qwen3`, `deepseek` / `r1`, `plain`.
    pub fn parse(s: &str) -> Option<Self> {
        match s.to_ascii_lowercase().as_str() {
            "chatml" | "qwen3" | "qwen" => Some(Self::ChatMl),
            "deepseek" | "r1" | "deepseek-r1" => Some(Self::DeepSeek),
            "plain" | "none" => Some(Self::Plain),
            _ => None,
        }
    }

    /// Whether the template opens a thinking block.
    pub fn thinks(self) -> bool {
        !matches!(self, Self::Plain)
    }

    /// Applies the template to an optional system message and one user message; the
    /// result ends where the model starts generating (inside the thinking block for the
    /// thinking templates).
    pub fn apply(self, system: Option<&str>, user: &str, delims: &Delimiters) -> String {
        match self {
            Self::ChatMl => {
                let mut s = String::with_capacity(user.len() + 128);
                if let Some(sys) = system {
                    s.push_str("<|im_start|>system\n");
                    s.push_str(sys);
                    s.push_str("<|im_end|>\n");
                }
                s.push_str("<|im_start|>user\n");
                s.push_str(user);
                s.push_str("<|im_end|>\n<|im_start|>assistant\n");
                s.push_str(&delims.think_start);
                s.push('\n');
                s
            }
            Self::DeepSeek => {
                let mut s = String::with_capacity(user.len() + 128);
                s.push_str("<｜begin▁of▁sentence｜>");
                if let Some(sys) = system {
                    s.push_str(sys);
                }
                s.push_str("<｜User｜>");
                s.push_str(user);
                s.push_str("<｜Assistant｜>");
                s.push_str(&delims.think_start);
                s.push('\n');
                s
            }
            Self::Plain => {
                let mut s = String::with_capacity(user.len() + 64);
                if let Some(sys) = system {
                    s.push_str(sys);
                    s.push_str("\n\n");
                }
                s.push_str(user);
                s.push('\n');
                s
            }
        }
    }

    /// The text that closes a thought before the answer: the early-stopping sentence when
    /// the thought was cut, then the end delimiter and a blank line.
    pub fn close_thought(delims: &Delimiters, cut: bool) -> String {
        let mut s = String::new();
        if cut {
            s.push_str(&delims.early_stop);
        }
        s.push_str(&delims.think_end);
        s.push_str("\n\n");
        s
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn chatml_opens_thinking() {
        let d = Delimiters::default();
        let p = Template::ChatMl.apply(Some("sys"), "hello", &d);
        assert_eq!(
            p,
            "<|im_start|>system\nsys<|im_end|>\n<|im_start|>user\nhello<|im_end|>\n<|im_start|>assistant\n<think>\n"
        );
        let p = Template::DeepSeek.apply(None, "hi", &d);
        assert!(p.ends_with("<｜Assistant｜><think>\n"));
        let p = Template::Plain.apply(None, "hi", &d);
        assert_eq!(p, "hi\n");
        assert!(!Template::Plain.thinks());
    }

    #[test]
    fn close_thought_adds_sentence_only_when_cut() {
        let d = Delimiters::default();
        assert_eq!(Template::close_thought(&d, false), "</think>\n\n");
        let c = Template::close_thought(&d, true);
        assert!(c.starts_with("\n\nConsidering the limited time"));
        assert!(c.ends_with("</think>\n\n"));
        assert_eq!(Template::parse("Qwen3"), Some(Template::ChatMl));
        assert_eq!(Template::parse("x"), None);
    }
}
