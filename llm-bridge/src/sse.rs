//! An incremental parser for `text/event-stream` (Server-Sent Events) as inference servers
//! send it: `data: {json}` lines, events separated by blank lines, `: comment` lines
//! (keep-alive pings), the end marker `data: [DONE]`.
//!
//! The rules, after the SSE specification: a line is `field: value` (one space after the
//! colon is dropped; a line without a colon is a field name with an empty value); `data`
//! lines are joined with `\n` into one event, dispatched at the blank line; `event`, `id`,
//! `retry` and every unknown field are ignored, as are comment lines (starting with `:`).
//! Two departures, for inference servers: the non-standard `error: {...}` line older
//! llama.cpp servers sent is handed out as [`SseItem::Error`] at once, and a `data: [DONE]`
//! line is the end of the stream at once, blank line or not (some servers omit it).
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
    /// The value of a legacy llama.cpp `error:` line (a server error, usually a JSON
    /// object with `code`, `message` and `type`).
    Error(&'a str),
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
    /// Items handed out so far.
    items: u64,
    /// Lines ignored so far (unknown fields).
    ignored: u64,
    /// The first ignored line.
    first_ignored: Option<SseLineError>,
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

    /// Items (events, `[DONE]`, error lines) handed out so far.
    pub fn items(&self) -> u64 {
        self.items
    }

    /// Lines with an unknown field ignored so far.
    pub fn ignored_lines(&self) -> u64 {
        self.ignored
    }

    /// The first line with an unknown field (ignored): when a response never had an
    /// event, this tells what it was instead (an HTML page, a JSON body).
    pub fn first_ignored(&self) -> Option<&SseLineError> {
        self.first_ignored.as_ref()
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
        let mut line = line.strip_suffix(b"\r").unwrap_or(line);
        if self.line_no == 1 {
            line = line.strip_prefix("\u{feff}".as_bytes()).unwrap_or(line); // BOM
        }
        if line.is_empty() {
            if self.has_pending {
                self.has_pending = false;
                let data = std::mem::take(&mut self.pending);
                self.emit(&data, sink);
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
                } else if value == "[DONE]" {
                    // The end marker ends the stream now: a final blank line may never
                    // come (some servers omit it and keep the connection open).
                    self.items += 1;
                    sink(SseItem::Done);
                } else {
                    // Fast path: a single data line followed by the blank line is the
                    // norm; we still have to wait for the blank line, so keep it.
                    self.pending.push_str(value);
                    self.has_pending = true;
                }
                Ok(())
            }
            b"error" => {
                let value = String::from_utf8_lossy(value);
                self.items += 1;
                sink(SseItem::Error(&value));
                Ok(())
            }
            _ => {
                // `event`, `id`, `retry`: nothing an inference stream needs; anything
                // else: ignored, as the SSE specification says.
                if !matches!(field, b"event" | b"id" | b"retry") {
                    self.ignored += 1;
                    if self.first_ignored.is_none() {
                        self.first_ignored = Some(self.err(line, "not an SSE field line"));
                    }
                }
                Ok(())
            }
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

    /// At end of stream: reads a last line without its newline and flushes an event that
    /// was not terminated by a blank line (some servers omit the final blank line).
    /// Returns whether an item was handed out.
    pub fn finish(&mut self, sink: &mut dyn FnMut(SseItem<'_>)) -> Result<bool, SseLineError> {
        let before = self.items;
        if !self.partial.is_empty() {
            let line = std::mem::take(&mut self.partial);
            self.line(&line, sink)?;
        }
        if self.has_pending {
            self.has_pending = false;
            let data = std::mem::take(&mut self.pending);
            self.emit(&data, sink);
        }
        Ok(self.items > before)
    }

    fn emit(&mut self, data: &str, sink: &mut dyn FnMut(SseItem<'_>)) {
        self.items += 1;
        if data == "[DONE]" {
            sink(SseItem::Done);
        } else {
            sink(SseItem::Data(data));
        }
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
            parser.feed(c, &mut |item| out.push(show(&item)))?;
        }
        Ok(out)
    }

    fn show(item: &SseItem<'_>) -> String {
        match item {
            SseItem::Data(d) => d.to_string(),
            SseItem::Done => "<DONE>".to_string(),
            SseItem::Error(e) => format!("<ERROR {e}>"),
        }
    }

    #[test]
    fn parses_events_comments_and_done() {
        let mut p = SseParser::new();
        let s = b": ping\n\ndata: {\"a\":1}\n\ndata: {\"b\":2}\r\n\r\nevent: x\ndata: [DONE]\n\n";
        let got = collect(&mut p, &[s]).unwrap();
        assert_eq!(got, vec!["{\"a\":1}", "{\"b\":2}", "<DONE>"]);
        assert!(!p.has_partial());
        assert_eq!(p.items(), 3);
        assert_eq!(p.ignored_lines(), 0);
    }

    #[test]
    fn any_split_point_gives_the_same_events() {
        let s = b"\xef\xbb\xbfdata: {\"text\":\"h\xc3\xa9llo\"}\n\ndata: line1\n: ping\ndata: line2\n\nfoo: bar\ndata:nospace\n\nerror: {\"code\":500}\n\ndata: [DONE]";
        let mut whole = SseParser::new();
        let mut expect = collect(&mut whole, &[s]).unwrap();
        whole.finish(&mut |i| expect.push(show(&i))).unwrap();
        assert_eq!(
            expect,
            vec![
                "{\"text\":\"h\u{e9}llo\"}",
                "line1\nline2",
                "nospace",
                "<ERROR {\"code\":500}>",
                "<DONE>"
            ]
        );
        for split in 0..s.len() {
            for split2 in split..s.len() {
                let mut p = SseParser::new();
                let mut got =
                    collect(&mut p, &[&s[..split], &s[split..split2], &s[split2..]]).unwrap();
                p.finish(&mut |i| got.push(show(&i))).unwrap();
                assert_eq!(got, expect, "split at {split},{split2}");
            }
        }
    }

    #[test]
    fn unknown_fields_are_ignored_and_the_first_is_remembered() {
        let mut p = SseParser::new();
        let got = collect(
            &mut p,
            &[b"data: {}\n\n<html>oops</html>\nfoo: bar\nid: 7\nretry: 10\nevent: ping\nnocolon\ndata: {\"x\":1}\n\n"],
        )
        .unwrap();
        assert_eq!(got, vec!["{}", "{\"x\":1}"]);
        assert_eq!(p.ignored_lines(), 3, "<html>, foo and nocolon");
        let first = p.first_ignored().expect("remembered");
        assert_eq!(first.line, 3);
        assert!(first.excerpt.starts_with("<html>"), "{first:?}");
    }

    #[test]
    fn a_line_without_colon_is_a_field_with_an_empty_value() {
        let mut p = SseParser::new();
        let got = collect(&mut p, &[b"data\n\ndata\ndata: x\n\n"]).unwrap();
        assert_eq!(got, vec!["", "\nx"]);
        let mut p = SseParser::new();
        let got = collect(&mut p, &[b"error\n\n"]).unwrap();
        assert_eq!(got, vec!["<ERROR >"]);
    }

    #[test]
    fn legacy_error_line_is_an_error_item_at_once() {
        let mut p = SseParser::new();
        let got = collect(
            &mut p,
            &[b"data: {\"a\":1}\n\nerror: {\"code\":500,\"message\":\"boom\",\"type\":\"server_error\"}\n"],
        )
        .unwrap();
        assert_eq!(
            got,
            vec![
                "{\"a\":1}",
                "<ERROR {\"code\":500,\"message\":\"boom\",\"type\":\"server_error\"}>"
            ]
        );
        assert_eq!(p.ignored_lines(), 0);
    }

    #[test]
    fn comment_lines_are_ignored_between_and_inside_events() {
        let mut p = SseParser::new();
        let got = collect(
            &mut p,
            &[b": keep-alive\n\n:\ndata: a\n: ping\ndata: b\n\n: x\n"],
        )
        .unwrap();
        assert_eq!(got, vec!["a\nb"]);
        assert_eq!(p.ignored_lines(), 0);
        assert!(p.first_ignored().is_none());
    }

    #[test]
    fn done_needs_no_blank_line() {
        // A `data: [DONE]` line ends the stream at once...
        let mut p = SseParser::new();
        let got = collect(&mut p, &[b"data: {\"a\":1}\n\ndata: [DONE]\n"]).unwrap();
        assert_eq!(got, vec!["{\"a\":1}", "<DONE>"]);
        // ...and at end of stream even without its newline.
        let mut p = SseParser::new();
        let mut got = collect(&mut p, &[b"data: {\"a\":1}\n\ndata: [DONE]"]).unwrap();
        assert_eq!(got, vec!["{\"a\":1}"]);
        assert!(p.finish(&mut |i| got.push(show(&i))).unwrap());
        assert_eq!(got, vec!["{\"a\":1}", "<DONE>"]);
    }

    #[test]
    fn data_that_is_not_utf8_is_reported_with_its_line() {
        let mut p = SseParser::new();
        let err = collect(&mut p, &[b"data: {}\n\ndata: \xff\xfe\n\n"]).unwrap_err();
        assert_eq!(err.line, 3);
        assert_eq!(err.reason, "data is not UTF-8");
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
        assert!(!p.finish(&mut |i| got.push(format!("{i:?}"))).unwrap());
    }
}
