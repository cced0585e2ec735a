//! A state as bytes, and copies that reuse storage.
//!
//! The executive hands states between threads in fixed-size shared-memory messages, and
//! its execution thread must not allocate after start-up: [`State::encode`] writes into a
//! caller's buffer, [`State::copy_from`] and [`Problem::predict_into`] reuse the
//! destination's storage. [`Problem::decode_state`] (allocating, for the receiving side)
//! checks every field against the problem, so a corrupted or foreign message is an error,
//! never a state the planner would trip over.
//!
//! Layout (little-endian): `u16` word count, the predicate words (`u64` each), `u16`
//! effect count, per effect `action: u8, tree: u8`, [`BIND_SLOTS`] object ids (`u16`),
//! [`MAX_EFFECT_NODES`] nodes (`counter: u8, completed: u8`), then `u16` created count,
//! the created ids (`u16`), and the turn (`u8`).

use crate::domain::{BIND_SLOTS, MAX_EFFECT_NODES};
use crate::error::StepError;
use crate::problem::{Action, ActiveEffect, NONE, NodeState, Problem, State, StepOutcome};

/// Why [`State::encode`] failed.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
#[error("the encoded state needs {needed} bytes, the buffer has {capacity}")]
pub struct EncodeStateError {
    /// Bytes the encoding needs.
    pub needed: usize,
    /// Bytes the buffer has.
    pub capacity: usize,
}

/// Why [`Problem::decode_state`] failed.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum DecodeStateError {
    /// The bytes end before the field.
    #[error("encoded state truncated at byte {at} (reading {field})")]
    Truncated {
        /// Byte offset.
        at: usize,
        /// The field being read.
        field: &'static str,
    },
    /// The predicate word count is not this problem's.
    #[error("encoded state has {got} predicate words, this problem has {expected}")]
    WordCount {
        /// In the bytes.
        got: usize,
        /// The problem's.
        expected: usize,
    },
    /// A field is out of range for this problem.
    #[error("encoded state: {field} {value} is out of range")]
    OutOfRange {
        /// The field.
        field: &'static str,
        /// Its value.
        value: u64,
    },
    /// Bytes are left after the turn.
    #[error("encoded state has {0} trailing bytes")]
    Trailing(usize),
}

impl State {
    /// Bytes [`State::encode`] writes.
    pub fn encoded_len(&self) -> usize {
        2 + 8 * self.bits.len()
            + 2
            + self.effects.len() * (2 + 2 * BIND_SLOTS + 2 * MAX_EFFECT_NODES)
            + 2
            + 2 * self.created.len()
            + 1
    }

    /// Writes the state into `out`; returns the bytes written. Never allocates.
    pub fn encode(&self, out: &mut [u8]) -> Result<usize, EncodeStateError> {
        let needed = self.encoded_len();
        if needed > out.len() || self.bits.len() > usize::from(u16::MAX) {
            return Err(EncodeStateError {
                needed,
                capacity: out.len(),
            });
        }
        let mut w = Writer { out, at: 0 };
        w.u16(self.bits.len() as u16);
        for &word in self.bits.iter() {
            w.bytes(&word.to_le_bytes());
        }
        w.u16(self.effects.len() as u16);
        for e in &self.effects {
            w.bytes(&[e.action, e.tree]);
            for b in e.bind {
                w.u16(b);
            }
            for n in e.nodes {
                w.bytes(&[n.counter, u8::from(n.completed)]);
            }
        }
        w.u16(self.created.len() as u16);
        for &c in &self.created {
            w.u16(c);
        }
        w.bytes(&[self.turn]);
        Ok(w.at)
    }

    /// Makes `self` equal to `other`, reusing `self`'s storage: no allocation when the
    /// word counts match and the lists have the capacity (see [`State::reserve`]).
    pub fn copy_from(&mut self, other: &State) {
        if self.bits.len() == other.bits.len() {
            self.bits.copy_from_slice(&other.bits);
        } else {
            self.bits = other.bits.clone();
        }
        self.effects.clear();
        self.effects.extend_from_slice(&other.effects);
        self.created.clear();
        self.created.extend_from_slice(&other.created);
        self.turn = other.turn;
    }
}

struct Writer<'a> {
    out: &'a mut [u8],
    at: usize,
}

impl Writer<'_> {
    fn bytes(&mut self, b: &[u8]) {
        self.out[self.at..self.at + b.len()].copy_from_slice(b);
        self.at += b.len();
    }
    fn u16(&mut self, v: u16) {
        self.bytes(&v.to_le_bytes());
    }
}

struct Reader<'a> {
    bytes: &'a [u8],
    at: usize,
}

impl<'a> Reader<'a> {
    fn take(&mut self, n: usize, field: &'static str) -> Result<&'a [u8], DecodeStateError> {
        let end = self.at + n;
        let s = self
            .bytes
            .get(self.at..end)
            .ok_or(DecodeStateError::Truncated { at: self.at, field })?;
        self.at = end;
        Ok(s)
    }
    fn u8(&mut self, field: &'static str) -> Result<u8, DecodeStateError> {
        Ok(self.take(1, field)?[0])
    }
    fn u16(&mut self, field: &'static str) -> Result<u16, DecodeStateError> {
        let b = self.take(2, field)?;
        Ok(u16::from_le_bytes([b[0], b[1]]))
    }
}

impl Problem {
    /// The state [`State::encode`] wrote, checked against this problem.
    pub fn decode_state(&self, bytes: &[u8]) -> Result<State, DecodeStateError> {
        let mut r = Reader { bytes, at: 0 };
        let words = usize::from(r.u16("word count")?);
        let expected = self.initial.bits.len();
        if words != expected {
            return Err(DecodeStateError::WordCount {
                got: words,
                expected,
            });
        }
        let mut bits = vec![0u64; words].into_boxed_slice();
        for w in bits.iter_mut() {
            let b = r.take(8, "predicate word")?;
            *w = u64::from_le_bytes(b.try_into().expect("8 bytes"));
        }
        let objects = self.objects.len();
        let obj = |field: &'static str, v: u16| {
            if v == NONE || usize::from(v) < objects {
                Ok(v)
            } else {
                Err(DecodeStateError::OutOfRange {
                    field,
                    value: u64::from(v),
                })
            }
        };
        let n_effects = usize::from(r.u16("effect count")?);
        let mut effects = Vec::with_capacity(n_effects);
        for _ in 0..n_effects {
            let action = r.u8("effect action")?;
            let def = self.domain.actions.get(usize::from(action)).ok_or(
                DecodeStateError::OutOfRange {
                    field: "effect action",
                    value: u64::from(action),
                },
            )?;
            let tree = r.u8("effect tree")?;
            if usize::from(tree) >= def.effects.len() {
                return Err(DecodeStateError::OutOfRange {
                    field: "effect tree",
                    value: u64::from(tree),
                });
            }
            let mut bind = [NONE; BIND_SLOTS];
            for b in bind.iter_mut() {
                *b = obj("effect binding", r.u16("effect binding")?)?;
            }
            let mut nodes = [NodeState::default(); MAX_EFFECT_NODES];
            for n in nodes.iter_mut() {
                n.counter = r.u8("effect counter")?;
                n.completed = match r.u8("effect completed")? {
                    0 => false,
                    1 => true,
                    v => {
                        return Err(DecodeStateError::OutOfRange {
                            field: "effect completed",
                            value: u64::from(v),
                        });
                    }
                };
            }
            effects.push(ActiveEffect {
                action,
                tree,
                bind,
                nodes,
            });
        }
        let n_created = usize::from(r.u16("created count")?);
        let mut created = Vec::with_capacity(n_created);
        for _ in 0..n_created {
            created.push(obj("created object", r.u16("created object")?)?);
        }
        let turn = r.u8("turn")?;
        if r.at != bytes.len() {
            return Err(DecodeStateError::Trailing(bytes.len() - r.at));
        }
        Ok(State {
            bits,
            effects,
            created,
            turn,
        })
    }

    /// [`Problem::predict`] into `out` (its storage reused: no allocation when `out` has
    /// room, see [`State::reserve`]). On an invalid action `out` holds `state`.
    pub fn predict_into(
        &self,
        state: &State,
        action: &Action,
        out: &mut State,
    ) -> Result<StepOutcome, StepError> {
        out.copy_from(state);
        self.step(out, action)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn walk(p: &Problem, n: usize) -> Vec<State> {
        let mut s = p.initial_state();
        let mut out = vec![s.clone()];
        for i in 0..n {
            let valid = p.valid_actions(&s);
            if valid.is_empty() {
                break;
            }
            let a = valid[(i * 7 + 3) % valid.len()];
            p.step(&mut s, &a).unwrap();
            out.push(s.clone());
        }
        out
    }

    #[test]
    fn states_round_trip_through_bytes() {
        for task in [
            "asynchronous/6_onion_soup",
            "asynchronous/3_tomato_burger_and_fries",
            "synchronous/9_onion_cheese_burger_and_lettuce_tomato_chicken_sandwich",
        ] {
            let p = Problem::load_instance(task, Some(42)).unwrap();
            for s in walk(&p, 60) {
                let mut buf = [0u8; 8192];
                let n = s.encode(&mut buf).unwrap();
                assert_eq!(n, s.encoded_len());
                let back = p.decode_state(&buf[..n]).unwrap();
                assert_eq!(back, s);
                assert_eq!(back.fingerprint(), s.fingerprint());
            }
        }
    }

    #[test]
    fn short_buffers_and_corrupt_bytes_are_errors() {
        let p = Problem::load_instance("synchronous/0_cheese_sandwich", Some(42)).unwrap();
        let s = p.initial_state();
        let mut small = [0u8; 4];
        let e = s.encode(&mut small).unwrap_err();
        assert_eq!(e.capacity, 4);
        let mut buf = [0u8; 4096];
        let n = s.encode(&mut buf).unwrap();
        assert!(matches!(
            p.decode_state(&buf[..n - 1]),
            Err(DecodeStateError::Truncated { field: "turn", .. })
        ));
        let mut wrong = buf;
        wrong[0] = wrong[0].wrapping_add(1);
        assert!(matches!(
            p.decode_state(&wrong[..n]),
            Err(DecodeStateError::WordCount { .. })
        ));
        assert!(matches!(
            p.decode_state(&buf[..n + 1]),
            Err(DecodeStateError::Trailing(1))
        ));
    }

    #[test]
    fn predict_into_equals_predict_and_copy_from_reuses_storage() {
        let p = Problem::load_instance("synchronous/3_burger", Some(84)).unwrap();
        let states = walk(&p, 30);
        let mut out = p.initial_state();
        out.reserve(256, 256);
        for s in &states {
            for a in p.valid_actions(s) {
                p.predict_into(s, &a, &mut out).unwrap();
                assert_eq!(out, p.predict(s, &a).unwrap());
            }
        }
        let mut c = p.initial_state();
        c.copy_from(states.last().unwrap());
        assert_eq!(&c, states.last().unwrap());
    }
}
