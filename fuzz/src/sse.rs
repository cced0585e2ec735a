//! Target `sse`: `pace_llm_bridge::sse::SseParser` on an arbitrary byte stream.
//!
//! Input: byte 0 seeds the chunking, the rest is the stream. The stream is parsed twice,
//! fed whole and fed in chunks of 1 to 32 bytes; the parser's documented property is
//! that any split gives the same items and the same error. Every data item is then
//! decoded as a stream chunk in every dialect (`dialect::decode_chunk`), as the bridge
//! does with each event.

use pace_llm_bridge::Dialect;
use pace_llm_bridge::dialect::decode_chunk;
use pace_llm_bridge::sse::{SseItem, SseLineError, SseParser};

use crate::Choices;

const DIALECTS: [Dialect; 5] = [
    Dialect::OpenAi,
    Dialect::Vllm,
    Dialect::LlamaCpp,
    Dialect::LlamaCppNative,
    Dialect::SgLang,
];

/// An item the parser handed out, owned.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Item {
    /// [`SseItem::Data`].
    Data(String),
    /// [`SseItem::Done`].
    Done,
    /// [`SseItem::Error`].
    Error(String),
}

fn own(item: SseItem<'_>) -> Item {
    match item {
        SseItem::Data(d) => Item::Data(d.to_owned()),
        SseItem::Done => Item::Done,
        SseItem::Error(e) => Item::Error(e.to_owned()),
    }
}

/// Parses `stream` fed in the given chunks; stops at the first error, as the bridge does.
pub fn parse<'a>(chunks: impl IntoIterator<Item = &'a [u8]>) -> (Vec<Item>, Option<SseLineError>) {
    let mut p = SseParser::new();
    let mut items = Vec::new();
    for c in chunks {
        if let Err(e) = p.feed(c, &mut |i| items.push(own(i))) {
            assert_eq!(p.items() as usize, items.len(), "items() counts the items");
            return (items, Some(e));
        }
    }
    let r = p.finish(&mut |i| items.push(own(i)));
    assert_eq!(p.items() as usize, items.len(), "items() counts the items");
    match r {
        Ok(_) => {
            assert!(!p.has_partial(), "nothing is left after finish");
            (items, None)
        }
        Err(e) => (items, Some(e)),
    }
}

/// The target.
pub fn run(data: &[u8]) {
    let Some((&seed, stream)) = data.split_first() else {
        return;
    };
    let whole = parse([stream]);
    let mut choices = Choices::new(&[seed]);
    let mut chunks = Vec::new();
    let mut rest = stream;
    while !rest.is_empty() {
        let n = (1 + choices.below(32)).min(rest.len());
        let (c, r) = rest.split_at(n);
        chunks.push(c);
        rest = r;
    }
    let split = parse(chunks.iter().copied());
    assert_eq!(whole, split, "feeding in chunks changes the result");
    if let Some(e) = &whole.1 {
        assert!(e.excerpt.len() <= 120 * 3, "the excerpt is short");
        assert!(e.line >= 1);
    }
    for item in &whole.0 {
        if let Item::Data(d) = item {
            for dialect in DIALECTS {
                let _ = decode_chunk(dialect, d);
            }
        }
    }
}
