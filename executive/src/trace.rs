//! The JSONL trace: one JSON object per line, written by a non-real-time thread from a
//! bounded queue (schema in `executive/TRACE.md`).
//!
//! Overflow policy: the producer never blocks; when the queue (4096 records) is full the
//! record is dropped and counted, and the writer appends a `{"kind":"dropped"}` record
//! with the count at the end. The file is flushed after every `step` record.

use crossbeam_channel::{Sender, bounded};
use std::io::Write;
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};

/// Queue capacity in records.
pub const QUEUE: usize = 4096;

/// The producer side (cheap to clone).
#[derive(Debug, Clone)]
pub struct TraceSink {
    tx: Sender<(serde_json::Value, bool)>,
    dropped: Arc<AtomicU64>,
}

impl TraceSink {
    /// Queues a record; `flush` asks the writer to flush after it. Never blocks.
    pub fn emit(&self, v: serde_json::Value, flush: bool) {
        if self.tx.try_send((v, flush)).is_err() {
            self.dropped.fetch_add(1, Ordering::Relaxed);
        }
    }
}

/// The writer thread.
#[derive(Debug)]
pub struct TraceWriter {
    handle: std::thread::JoinHandle<std::io::Result<()>>,
}

impl TraceWriter {
    /// Creates `path` and starts the writer thread.
    pub fn start(path: &std::path::Path) -> std::io::Result<(TraceSink, TraceWriter)> {
        let file = std::fs::File::create(path)?;
        let (tx, rx) = bounded::<(serde_json::Value, bool)>(QUEUE);
        let dropped = Arc::new(AtomicU64::new(0));
        let d = dropped.clone();
        let handle = std::thread::Builder::new()
            .name("pace-trace".into())
            .spawn(move || {
                let mut w = std::io::BufWriter::new(file);
                for (v, flush) in rx {
                    serde_json::to_writer(&mut w, &v)?;
                    w.write_all(b"\n")?;
                    if flush {
                        w.flush()?;
                    }
                }
                let n = d.load(Ordering::Relaxed);
                if n > 0 {
                    writeln!(w, "{}", serde_json::json!({"kind": "dropped", "count": n}))?;
                }
                w.flush()
            })?;
        Ok((TraceSink { tx, dropped }, TraceWriter { handle }))
    }

    /// Waits for the writer to drain the queue (after every sink is dropped).
    pub fn finish(self) -> std::io::Result<()> {
        self.handle
            .join()
            .unwrap_or_else(|_| Err(std::io::Error::other("trace writer panicked")))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn writes_one_object_per_line() {
        let path = std::env::temp_dir().join(format!("pace-trace-{}.jsonl", std::process::id()));
        let (sink, w) = TraceWriter::start(&path).unwrap();
        sink.emit(serde_json::json!({"kind": "a"}), false);
        sink.emit(serde_json::json!({"kind": "step", "step": 0}), true);
        drop(sink);
        w.finish().unwrap();
        let text = std::fs::read_to_string(&path).unwrap();
        let lines: Vec<serde_json::Value> = text
            .lines()
            .map(|l| serde_json::from_str(l).unwrap())
            .collect();
        assert_eq!(lines.len(), 2);
        assert_eq!(lines[1]["step"], 0);
        let _ = std::fs::remove_file(&path);
    }
}
