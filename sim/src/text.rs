//! The observation text an LLM agent sees, exactly as Robotouille renders it, and the
//! parser that turns such a text back into a state.

use std::fmt::Write as _;

use crate::domain::Template;
use crate::error::ObservationParseError;
use crate::problem::{ObjId, Problem, State};

impl Problem {
    /// The full observation: one block per object, the valid actions and the goal.
    pub fn observation_text(&self, state: &State) -> String {
        let mut out = self.state_text(state);
        out.push_str("\n\nValid Actions:\n");
        let mut first = true;
        let mut buf = String::new();
        self.for_each_valid_action(state, |a| {
            if !first {
                out.push('\n');
            }
            first = false;
            buf.clear();
            self.write_action_text(&a, &mut buf);
            out.push_str(&buf);
        });
        out.push_str("\n\nGoal: ");
        out.push_str(&self.goal_description);
        out
    }

    /// The valid action strings in Robotouille's order.
    pub fn valid_action_texts(&self, state: &State) -> Vec<String> {
        self.valid_actions(state)
            .iter()
            .map(|a| self.action_text(a))
            .collect()
    }

    /// The object blocks of the observation (without valid actions and goal).
    pub fn state_text(&self, state: &State) -> String {
        let order: Vec<ObjId> = self.state_objects(state).collect();
        let mut lines: Vec<Vec<String>> = vec![Vec::new(); self.objects.len()];
        self.for_each_true_atom(state, |p, args| {
            let pdef = &self.domain.predicates[p as usize];
            for (pos, &obj) in args.iter().enumerate() {
                if let Some(t) = pdef.descriptors.get(pos) {
                    let mut s = String::new();
                    t.render_with(&mut s, |s, slot| {
                        let _ = s.write_str(self.object_name(args[slot]));
                    });
                    lines[obj as usize].push(s);
                }
            }
        });
        let mut out = String::new();
        for (i, &obj) in order.iter().enumerate() {
            if i > 0 {
                out.push_str("\n\n");
            }
            let o = &self.objects[obj as usize];
            let ty = &self.domain.types[o.ty as usize];
            let mut cap = ty.chars();
            if let Some(c) = cap.next() {
                out.extend(c.to_uppercase());
                out.push_str(cap.as_str());
            }
            let _ = write!(out, " {}:", o.name);
            for l in &lines[obj as usize] {
                out.push('\n');
                out.push_str(l);
            }
        }
        out
    }

    /// Parses an observation text (or just its object blocks) back into a state. The
    /// text shows every true predicate but not the timers of running effects, so the
    /// result has an empty effect list: use [`State::same_observable`] to compare.
    pub fn parse_observation(&self, text: &str) -> Result<State, ObservationParseError> {
        let body = match text.find("\n\nValid Actions:") {
            Some(i) => &text[..i],
            None => text,
        };
        let mut state = self.initial_state();
        state.bits.iter_mut().for_each(|w| *w = 0);
        state.effects.clear();
        state.created.clear();
        let mut current: Option<ObjId> = None;
        for (ln, line) in body.lines().enumerate() {
            let line_no = ln + 1;
            if line.is_empty() {
                current = None;
                continue;
            }
            if current.is_none() {
                let header = line
                    .strip_suffix(':')
                    .ok_or_else(|| ObservationParseError::Line {
                        line: line_no,
                        message: format!(
                            "expected an object header like `Station table1:`, got `{line}`"
                        ),
                    })?;
                let (ty, name) =
                    header
                        .split_once(' ')
                        .ok_or_else(|| ObservationParseError::Line {
                            line: line_no,
                            message: format!("malformed object header `{line}`"),
                        })?;
                let obj = self
                    .object_by_name(name)
                    .ok_or_else(|| ObservationParseError::Line {
                        line: line_no,
                        message: format!("unknown object `{name}`"),
                    })?;
                let info = &self.objects[obj as usize];
                if !self.domain.types[info.ty as usize].eq_ignore_ascii_case(ty) {
                    return Err(ObservationParseError::Line {
                        line: line_no,
                        message: format!(
                            "`{name}` is a {}, not a {ty}",
                            self.domain.types[info.ty as usize]
                        ),
                    });
                }
                if info.creation_base.is_some() && !state.created.contains(&obj) {
                    state.created.push(obj);
                }
                current = Some(obj);
                continue;
            }
            let obj = current.unwrap_or(ObjId::MAX);
            let (p, args) =
                self.match_line(obj, line)
                    .ok_or_else(|| ObservationParseError::Line {
                        line: line_no,
                        message: format!(
                            "`{line}` is not a sentence of any predicate about `{}`",
                            self.object_name(obj)
                        ),
                    })?;
            let bit = self.atom(p, &args);
            state.bits[bit / 64] |= 1u64 << (bit % 64);
        }
        // Creation slots must be used in order for the created objects to be consistent.
        for (base, slots) in self.creation_slots.iter().enumerate() {
            let used: Vec<ObjId> = state
                .created
                .iter()
                .copied()
                .filter(|&o| self.objects[o as usize].creation_base == Some(base as u8))
                .collect();
            if used.iter().zip(slots).any(|(a, b)| a != b) {
                return Err(ObservationParseError::Structure(format!(
                    "created objects {:?} are not the first ones of their kind",
                    used.iter()
                        .map(|&o| self.object_name(o))
                        .collect::<Vec<_>>()
                )));
            }
        }
        Ok(state)
    }

    fn match_line(&self, obj: ObjId, line: &str) -> Option<(u16, Vec<ObjId>)> {
        let ty = self.objects[obj as usize].ty;
        for (pi, p) in self.domain.predicates.iter().enumerate() {
            for (pos, t) in p.descriptors.iter().enumerate() {
                if p.params[pos] != ty {
                    continue;
                }
                if let Some(args) = self.match_template(t, &p.params, line)
                    && args[pos] == obj
                {
                    return Some((pi as u16, args));
                }
            }
        }
        None
    }

    fn match_template(&self, t: &Template, types: &[u8], line: &str) -> Option<Vec<ObjId>> {
        let slots = t.match_text(line)?;
        let mut args = vec![ObjId::MAX; types.len()];
        for (slot, name) in slots {
            let o = self.object_by_name(name)?;
            if self.objects[o as usize].ty != types[slot]
                || (args[slot] != ObjId::MAX && args[slot] != o)
            {
                return None;
            }
            args[slot] = o;
        }
        args.iter().all(|&a| a != ObjId::MAX).then_some(args)
    }
}
