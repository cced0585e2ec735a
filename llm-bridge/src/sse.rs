//! An incremental parser for `text/event-stream` (Server-Sent Events) as inference servers
//! send it: `data: {json}` lines, events separated by blank lines, `: comment` lines
//! (keep-alive pings), the end marker `data: [DONE]`.
//!
//! The parser is fed arbitrary byte slices (whatever one `read` returned) and hands out
//! complete events. It never allocates per event beyond the event's own data when an
//! event's data spans reads or several `data:` lines; the common case (one `data:` line,
//! within one read) is handed out as a borrowed slice.

/// One parsed item of the stream.
#[derive(Debug, PartialEq, Eq)]
pub enum SseItem<'a> {
    /// The data of one event (several `data:` lines joined with `\n`).
    Data(&'a str),
    /// `data: [DONE]`: the server's end-of-stream marker.
    Done,
}

/// A line that is not valid SSE for an inference stream.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct SseLineError {
    /// 1-based line number in the stream.
    pub line: u64,
    /// The start of the offending line (at most 120 bytes, lossy UTF-8).
    pub excerpt: String,
    /// What is wrong with it.
    pub reason: &'static str,
}

/// Incremental SSE parser. Feed bytes with [`SseParser::feed`].
#[derive(Debug, Default)]
pub struct SseParser {
    /// Bytes of an incomplete line carried over from the previous feed.
    partial: Vec<u8>,
    /// Data of the event being assembled when it has more than one `data:` line.
    pending: String,
    /// Whether `pending` holds a data line of the current event.
    has_pending: bool,
    line_no: u64,
    bytes: u64,
}

impl SseParser {
    /// A new parser at the start of a stream.
    pub fn new() -> Self {
        Self::default()
    }

    /// Lines seen so far.
    pub fn lines(&self) -> u64 {
        self.line_no
    }

    /// Bytes fed so far.
    pub fn bytes(&self) -> u64 {
        self.bytes
    }

    /// Whether a line or event is incomplete (bytes fed that did not yet form an event).
    pub fn has_partial(&self) -> bool {
        !self.partial.is_empty() || self.has_pending
    }

    /// Feeds a chunk of the stream; calls `sink` for every complete event. Stops at the
    /// first malformed line and returns its error.
    pub fn feed(
        &mut self,
        chunk: &[u8],
        sink: &mut dyn FnMut(SseItem<'_>),
    ) -> Result<(), SseLineError> {
        self.bytes += chunk.len() as u64;
        let mut rest = chunk;
        if !self.partial.is_empty() {
            match memchr_nl(rest) {
                None => {
                    self.partial.extend_from_slice(rest);
                    return Ok(());
                }
                Some(i) => {
                    let mut line = std::mem::take(&mut self.partial);
                    line.extend_from_slice(&rest[..i]);
                    rest = &rest[i + 1..];
                    let r = self.line(&line, sink);
                    line.clear();
                    self.partial = line;
                    r?;
                }
            }
        }
        while let Some(i) = memchr_nl(rest) {
            let line = &rest[..i];
            rest = &rest[i + 1..];
            self.line(line, sink)?;
        }
        self.partial.extend_from_slice(rest);
        Ok(())
    }

    fn line(&mut self, line: &[u8], sink: &mut dyn FnMut(SseItem<'_>)) -> Result<(), SseLineError> {
        self.line_no += 1;
        let line = line.strip_suffix(b"\r").unwrap_or(line);
        if line.is_empty() {
            if self.has_pending {
                self.has_pending = false;
                let data = std::mem::take(&mut self.pending);
                emit(&data, sink);
                self.pending = data;
                self.pending.clear();
            }
            return Ok(());
        }
        if line[0] == b':' {
            return Ok(()); // comment / keep-alive
        }
        let (field, value) = match line.iter().position(|&b| b == b':') {
            Some(i) => {
                let v = &line[i + 1..];
                (&line[..i], v.strip_prefix(b" ").unwrap_or(v))
            }
            None => (line, &b""[..]),
        };
        match field {
            b"data" => {
                let value =
                    std::str::from_utf8(value).map_err(|_| self.err(line, "data is not UTF-8"))?;
                if self.has_pending {
                    self.pending.push('\n');
                    self.pending.push_str(value);
                } else {
                    // Fast path: a single data line followed by the blank line is the
                    // norm; we still have to wait for the blank line, so keep it.
                    self.pending.push_str(value);
                    self.has_pending = true;
                }
                Ok(())
            }
            b"event" | b"id" | b"retry" => Ok(()),
            _ => Err(self.err(
                line,
                "unknown SSE field (expected data:, event:, id:, retry: or :comment)",
            )),
        }
    }

    fn err(&self, line: &[u8], reason: &'static str) -> SseLineError {
        let n = line.len().min(120);
        SseLineError {
            line: self.line_no,
            excerpt: String::from_utf8_lossy(&line[..n]).into_owned(),
            reason,
        }
    }

    /// Flushes an event that was not terminated by a blank line at end of stream (some
    /// servers omit the final blank line). Returns whether an event was emitted.
    pub fn finish(&mut self, sink: &mut dyn FnMut(SseItem<'_>)) -> Result<bool, SseLineError> {
        if !self.partial.is_empty() {
            let line = std::mem::take(&mut self.partial);
            self.line(&line, sink)?;
        }
        if self.has_pending {
            self.has_pending = false;
            let data = std::mem::take(&mut self.pending);
            emit(&data, sink);
            return Ok(true);
        }
        Ok(false)
    }
}

fn emit(data: &str, sink: &mut dyn FnMut(SseItem<'_>)) {
    if data == "[DONE]" {
        sink(SseItem::Done);
    } else {
        sink(SseItem::Data(data));
    }
}

#[inline]
fn memchr_nl(s: &[u8]) -> Option<usize> {
    s.iter().position(|&b| b == b'\n')
}

#[cfg(test)]
mod tests {
    use super::*;

    fn collect(parser: &mut SseParser, chunks: &[&[u8]]) -> Result<Vec<String>, SseLineError> {
        let mut out = Vec::new();
        for c in chunks {
            parser.feed(c, &mut |item| {
                out.push(match item {
                    SseItem::Data(d) => d.to_string(),
                    SseItem::Done => "<DONE>".to_string(),
                })
            })?;
        }
        Ok(out)
    }

    #[test]
    fn parses_events_comments_and_done() {
        let mut p = SseParser::new();
        let s = b": ping\n\ndata: {\"a\":1}\n\ndata: {\"b\":2}\r\n\r\nevent: x\ndata: [DONE]\n\n";
        let got = collect(&mut p, &[s]).unwrap();
        assert_eq!(got, vec!["{\"a\":1}", "{\"b\":2}", "<DONE>"]);
        assert!(!p.has_partial());
    }

    #[test]
    fn any_split_point_gives_the_same_events() {
        let s = b"data: {\"text\":\"h\xc3\xa9llo\"}\n\ndata: line1\ndata: line2\n\ndata:nospace\n\ndata: [DONE]\n\n";
        let mut whole = SseParser::new();
        let expect = collect(&mut whole, &[s]).unwrap();
        assert_eq!(expect.len(), 4);
        assert_eq!(expect[1], "line1\nline2");
        assert_eq!(expect[2], "nospace");
        for split in 0..s.len() {
            for split2 in split..s.len() {
                let mut p = SseParser::new();
                let got = collect(&mut p, &[&s[..split], &s[split..split2], &s[split2..]]).unwrap();
                assert_eq!(got, expect, "split at {split},{split2}");
            }
        }
    }

    #[test]
    fn malformed_line_is_reported_with_its_number() {
        let mut p = SseParser::new();
        let err = collect(&mut p, &[b"data: {}\n\n<html>oops</html>\n"]).unwrap_err();
        assert_eq!(err.line, 3);
        assert!(err.excerpt.starts_with("<html>"));
    }

    #[test]
    fn finish_flushes_unterminated_event() {
        let mut p = SseParser::new();
        let mut got = Vec::new();
        p.feed(b"data: {\"x\":1}", &mut |i| got.push(format!("{i:?}")))
            .unwrap();
        assert!(got.is_empty());
        assert!(p.finish(&mut |i| got.push(format!("{i:?}"))).unwrap());
        assert_eq!(got, vec!["Data(\"{\\\"x\\\":1}\")"]);
    }
}
