//! The valid actions of a state (Robotouille's order, without trying every tuple), the
//! validity test, and action strings: formatting and parsing.

use super::{Action, NONE, ObjId, Problem, State};
use crate::domain::{ActionDef, Lit, MAX_PARAMS, PLAYER_TYPE};
use crate::error::ParseActionError;

impl Problem {
    /// The player whose turn it is, or `None` in a domain without players.
    fn current_player(&self, state: &State) -> Option<ObjId> {
        let r = self.type_range.get(PLAYER_TYPE as usize)?;
        let n = self.type_initial[PLAYER_TYPE as usize];
        (n > 0).then(|| r.start + (state.turn as u16 % n))
    }

    /// Every valid action in Robotouille's order: actions in domain order, groundings in
    /// Cartesian-product order over the parameters (first-appearance order), objects in
    /// state order.
    pub fn valid_actions(&self, state: &State) -> Vec<Action> {
        let mut out = Vec::new();
        self.for_each_valid_action(state, |a| out.push(a));
        out
    }

    /// Calls `f` for every valid action, in the order of [`Problem::valid_actions`],
    /// without allocating.
    pub fn for_each_valid_action(&self, state: &State, mut f: impl FnMut(Action)) {
        let player = self.current_player(state);
        for (ai, def) in self.domain.actions.iter().enumerate() {
            let args = [NONE; MAX_PARAMS];
            if !def.nullary.iter().all(|l| self.lit_holds(state, l, &args)) {
                continue;
            }
            Grounder {
                problem: self,
                state,
                def,
                player,
                action: Action {
                    def: ai as u8,
                    args,
                },
                f: &mut f,
            }
            .ground(0);
        }
    }

    /// The bit of `lit` for object `o` at argument `pos` is `base + o * stride` (wrapping),
    /// the other arguments taken from `args`; returns `(base, stride)`.
    fn lit_line(&self, lit: &Lit, pos: usize, args: &[ObjId; MAX_PARAMS]) -> (usize, usize) {
        let stride = &self.pred_stride[lit.pred as usize];
        let mut base = self.pred_origin[lit.pred as usize];
        for i in (0..lit.arity as usize).filter(|&i| i != pos) {
            base = base.wrapping_add(args[lit.args[i] as usize] as usize * stride[i] as usize);
        }
        (base, stride[pos] as usize)
    }

    /// Whether `action` is valid in `state`: its objects exist, are distinct, have the
    /// parameter types, and every precondition holds.
    pub fn is_valid(&self, state: &State, action: &Action) -> bool {
        let Some(def) = self.domain.actions.get(action.def as usize) else {
            return false;
        };
        let n = def.param_types.len();
        if action.args[n..].iter().any(|&a| a != NONE) {
            return false;
        }
        let player = self.current_player(state);
        for k in 0..n {
            let o = action.args[k];
            if o as usize >= self.objects.len()
                || self.objects[o as usize].ty != def.param_types[k]
                || !self.exists(state, o)
                || action.args[..k].contains(&o)
                || (def.param_types[k] == PLAYER_TYPE && player.is_some_and(|p| p != o))
            {
                return false;
            }
        }
        def.precons
            .iter()
            .all(|l| self.lit_holds(state, l, &action.args))
    }

    /// The action string exactly as Robotouille formats it.
    pub fn action_text(&self, action: &Action) -> String {
        let mut s = String::new();
        self.write_action_text(action, &mut s);
        s
    }

    /// Writes the action string into any `fmt::Write` (a fixed-capacity string, say).
    pub fn write_action_text(&self, action: &Action, out: &mut impl core::fmt::Write) {
        let def = &self.domain.actions[action.def as usize];
        def.template.render_with(out, |out, slot| {
            let o = action.args[slot];
            let name = if o == NONE { "?" } else { self.object_name(o) };
            let _ = out.write_str(name);
        });
    }

    /// The valid action whose string is exactly `text` (after trimming surrounding
    /// whitespace, as Robotouille's agent does).
    pub fn parse_action(&self, state: &State, text: &str) -> Result<Action, ParseActionError> {
        let wanted = text.trim();
        let mut found = None;
        let mut buf = String::new();
        self.for_each_valid_action(state, |a| {
            if found.is_none() {
                buf.clear();
                self.write_action_text(&a, &mut buf);
                if buf == wanted {
                    found = Some(a);
                }
            }
        });
        found.ok_or_else(|| self.not_valid(wanted))
    }

    /// Like [`Problem::parse_action`], but ignores case, runs of whitespace and
    /// surrounding punctuation or quotes.
    pub fn parse_action_tolerant(
        &self,
        state: &State,
        text: &str,
    ) -> Result<Action, ParseActionError> {
        if let Ok(a) = self.parse_action(state, text) {
            return Ok(a);
        }
        let wanted = normalize(text);
        let mut found = None;
        let mut buf = String::new();
        self.for_each_valid_action(state, |a| {
            if found.is_none() {
                buf.clear();
                self.write_action_text(&a, &mut buf);
                if normalize(&buf) == wanted {
                    found = Some(a);
                }
            }
        });
        found.ok_or_else(|| self.not_valid(text.trim()))
    }

    /// Parses an action string against the domain's templates whether or not the action
    /// is valid now. Parameters that the template does not show (fill-bowl's station and
    /// meal, say) are taken from the first grounding that matches the shown ones.
    pub fn parse_action_any(&self, state: &State, text: &str) -> Result<Action, ParseActionError> {
        let wanted = text.trim();
        if let Ok(a) = self.parse_action(state, wanted) {
            return Ok(a);
        }
        for (ai, def) in self.domain.actions.iter().enumerate() {
            let Some(slots) = def.template.match_text(wanted) else {
                continue;
            };
            let mut args = [NONE; MAX_PARAMS];
            let mut ok = true;
            for (slot, name) in slots {
                match self.object_by_name(name) {
                    Some(o) if self.objects[o as usize].ty == def.param_types[slot] => {
                        if args[slot] != NONE && args[slot] != o {
                            ok = false;
                        }
                        args[slot] = o;
                    }
                    _ => ok = false,
                }
            }
            if !ok {
                continue;
            }
            let n = def.param_types.len();
            if (0..n).all(|k| args[k] != NONE) {
                return Ok(Action {
                    def: ai as u8,
                    args,
                });
            }
            // Fill hidden parameters with the first existing objects of their type.
            for k in 0..n {
                if args[k] == NONE {
                    args[k] = self
                        .objects_of_type(state, def.param_types[k])
                        .find(|o| !args.contains(o))
                        .unwrap_or(NONE);
                }
            }
            if (0..n).all(|k| args[k] != NONE) {
                return Ok(Action {
                    def: ai as u8,
                    args,
                });
            }
        }
        Err(ParseActionError::Unknown {
            text: wanted.to_owned(),
        })
    }

    fn not_valid(&self, text: &str) -> ParseActionError {
        let known = self
            .domain
            .actions
            .iter()
            .any(|d| d.template.match_text(text).is_some());
        if known {
            ParseActionError::NotValidNow {
                text: text.to_owned(),
            }
        } else {
            ParseActionError::Unknown {
                text: text.to_owned(),
            }
        }
    }
}

/// Enumerates the valid groundings of one action definition by following its plan.
struct Grounder<'a, F> {
    problem: &'a Problem,
    state: &'a State,
    def: &'a ActionDef,
    player: Option<ObjId>,
    /// The grounding so far: parameters of later steps are `NONE`.
    action: Action,
    f: &'a mut F,
}

impl<F: FnMut(Action)> Grounder<'_, F> {
    /// Runs the plan's steps `step..` in every valid way, in Cartesian-product order over
    /// objects in state order, and calls `f` for each complete grounding.
    fn ground(&mut self, step: usize) {
        let (p, state) = (self.problem, self.state);
        let Some(plan) = self.def.ground.get(step) else {
            (self.f)(self.action);
            return;
        };
        let ty = plan.ty;
        if ty == PLAYER_TYPE
            && let Some(player) = self.player
        {
            // Only the player whose turn it is can act.
            self.try_bind(step, player, true);
            return;
        }
        let Some((lit, pos)) = plan.source else {
            // No precondition to read candidates from: try every existing object.
            for obj in p.objects_of_type(state, ty) {
                self.try_bind(step, obj, true);
            }
            return;
        };
        // Candidates make the source literal true: read its bits with the other arguments
        // bound, initial objects first (slot order is state order), then the created ones
        // in creation order.
        let (base, stride) = p.lit_line(&lit, pos as usize, &self.action.args);
        let start = p.type_range[ty as usize].start;
        let initial = p.type_initial[ty as usize] as usize;
        let first = base.wrapping_add(start as usize * stride);
        if stride == 1 {
            for_each_set_bit(&state.bits, first, initial, |i| {
                self.try_bind(step, start + i as ObjId, false);
            });
        } else {
            for i in 0..initial {
                if state.get(first + i * stride) {
                    self.try_bind(step, start + i as ObjId, false);
                }
            }
        }
        for &obj in &state.created {
            if p.objects[obj as usize].ty == ty
                && state.get(base.wrapping_add(obj as usize * stride))
            {
                self.try_bind(step, obj, false);
            }
        }
    }

    /// Binds the parameter of `step` to `obj` if that keeps the grounding valid so far
    /// (distinct objects, the step's checks, and its source literal unless `obj` was read
    /// from it), then runs the remaining steps.
    fn try_bind(&mut self, step: usize, obj: ObjId, check_source: bool) {
        let plan = &self.def.ground[step];
        let args = &mut self.action.args;
        if plan.distinct_from.iter().any(|&j| args[j as usize] == obj) {
            return;
        }
        args[plan.param as usize] = obj;
        let holds = |l: &Lit| self.problem.lit_holds(self.state, l, &self.action.args);
        let valid = (!check_source || plan.source.is_none_or(|(l, _)| holds(&l)))
            && plan.checks.iter().all(holds);
        if valid {
            self.ground(step + 1);
        }
        self.action.args[plan.param as usize] = NONE;
    }
}

/// Calls `f(i)` for every set bit `start + i` with `i < len`, in increasing order.
fn for_each_set_bit(bits: &[u64], start: usize, len: usize, mut f: impl FnMut(usize)) {
    let end = start + len;
    let mut w = start / 64;
    while w * 64 < end {
        let lo = w * 64;
        let mut word = bits[w];
        if lo < start {
            word &= !0u64 << (start - lo);
        }
        if end - lo < 64 {
            word &= (1u64 << (end - lo)) - 1;
        }
        while word != 0 {
            f(lo + word.trailing_zeros() as usize - start);
            word &= word - 1;
        }
        w += 1;
    }
}

fn normalize(text: &str) -> String {
    let trimmed = text
        .trim()
        .trim_matches(|c: char| c.is_ascii_punctuation() || c.is_whitespace());
    trimmed
        .split_whitespace()
        .collect::<Vec<_>>()
        .join(" ")
        .to_lowercase()
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The definition of the order: every tuple of existing objects, parameters in order
    /// and the last one fastest, kept when `is_valid`.
    fn reference_valid_actions(p: &Problem, state: &State) -> Vec<Action> {
        let mut out = Vec::new();
        for (ai, def) in p.domain.actions.iter().enumerate() {
            let per_param: Vec<Vec<ObjId>> = def
                .param_types
                .iter()
                .map(|&t| p.objects_of_type(state, t).collect())
                .collect();
            let mut tuples = vec![Vec::new()];
            for objs in &per_param {
                tuples = tuples
                    .iter()
                    .flat_map(|t| objs.iter().map(move |&o| [t.clone(), vec![o]].concat()))
                    .collect();
            }
            for t in tuples {
                let mut action = Action {
                    def: ai as u8,
                    args: [NONE; MAX_PARAMS],
                };
                action.args[..t.len()].copy_from_slice(&t);
                if p.is_valid(state, &action) {
                    out.push(action);
                }
            }
        }
        out
    }

    #[test]
    fn grounding_matches_the_cartesian_product_on_planner_and_random_walks() {
        for (i, (task, seed)) in Problem::instance_names().into_iter().enumerate() {
            let p = Problem::load_instance(&task, Some(seed)).unwrap();
            let mut planner = crate::plan::FastPlanner::new(&p);
            let mut rng = 0x2545_f491_4f6c_dd1d_u64 ^ i as u64;
            for walk in 0..2 {
                let mut s = p.initial_state();
                for _ in 0..p.step_limit().unwrap_or(40).min(60) {
                    let valid = p.valid_actions(&s);
                    assert_eq!(valid, reference_valid_actions(&p, &s), "{task} {seed}");
                    let a = if walk == 0 {
                        match planner.next_action(&s).unwrap() {
                            Some(a) => a,
                            None => break,
                        }
                    } else {
                        rng ^= rng << 13;
                        rng ^= rng >> 7;
                        rng ^= rng << 17;
                        valid[(rng % valid.len() as u64) as usize]
                    };
                    if p.step(&mut s, &a).unwrap().done {
                        break;
                    }
                }
            }
        }
    }
}
