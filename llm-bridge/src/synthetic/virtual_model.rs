//! The synthetic reasoning model in process, on virtual time: what a [`Session`] on the
//! portable path would get from a [`SyntheticServer`] for the same request, computed
//! instead of streamed. No HTTP, no threads, no sleeping; the token arrival times come
//! from the model's rate and prefill model.
//!
//! The content (thinking text, token counts, answer, stop reason) is drawn by the same
//! code as the server's ([`plan_request`], [`time_to_first_token`]); the conformance test
//! `virtual_model_matches_the_server` checks it against a real session on loopback. What
//! it leaves out: the loopback round trip and the HTTP parsing (tens to hundreds of
//! microseconds per request), and the server's per-connection scheduling.
//!
//! [`Session`]: crate::Session
//! [`SyntheticServer`]: super::SyntheticServer

use std::collections::VecDeque;
use std::sync::Arc;
use std::time::Duration;

use super::{Gen, SyntheticConfig, find_stop, plan_request, push_cache, time_to_first_token};
use crate::constraint::{ConstraintField, answer_texts};
use crate::dialect::ThinkEnd;
use crate::error::{Phase, ServeError, ThinkError};
use crate::oracle::Oracle;
use crate::session::{EndedBy, StopReason, ThinkOutcome, ThinkRequest, TokenSource};
use crate::speed::SpeedEstimator;
use crate::template::Template;

/// When the parts of a virtual thought arrived, as offsets from the request's start.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct VirtualTimeline {
    /// Every thinking chunk received.
    pub thinking: Vec<Duration>,
    /// The thinking phase was over (stream ended, budget reached, or cut).
    pub thinking_done: Duration,
    /// Every answer chunk received.
    pub answer: Vec<Duration>,
    /// The whole request was over (the session would return now).
    pub end: Duration,
}

/// A virtual thought: the session's outcome and its timeline.
#[derive(Debug, Clone)]
pub struct VirtualThought {
    /// What [`crate::Session::think`] would return.
    pub outcome: ThinkOutcome,
    /// When it happened.
    pub timeline: VirtualTimeline,
    /// The prompts sent (for the prefix cache, on commit).
    prompts: Vec<String>,
    /// The speed sample the session would record: tokens, decode time, first token.
    speed_sample: Option<(u32, Duration, Duration)>,
}

/// The synthetic model as a function of virtual time (see the module docs).
pub struct VirtualModel {
    cfg: SyntheticConfig,
    oracle: Arc<dyn Oracle>,
    cache: VecDeque<String>,
    speed: SpeedEstimator,
}

impl std::fmt::Debug for VirtualModel {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("VirtualModel")
            .field("cfg", &self.cfg)
            .finish_non_exhaustive()
    }
}

/// The chunks one request would stream: `(arrival, text, usage)` for every non-empty
/// piece (usage: the tokens generated so far, as continuous usage stats report them),
/// the tokens generated and how the request finished.
struct Emitted {
    pieces: Vec<(Duration, String, u32)>,
    generated: u32,
    length: bool,
    /// When the server was done generating (the last token's due time).
    done: Duration,
}

/// The server's generation loop without the sockets: the same stop-sequence handling,
/// token by token.
fn emit(g: &Gen, max_tokens: u32, stops: &[String], first_at: Duration, iv: Duration) -> Emitted {
    let max_stop = stops.iter().map(String::len).max().unwrap_or(0);
    let mut out_text = String::new();
    let mut emitted = 0usize;
    let mut pieces = Vec::new();
    let mut n = 0u32;
    let mut length = false;
    let mut done = first_at;
    loop {
        if n >= max_tokens {
            length = true;
            break;
        }
        let Some(tok) = g.token(n) else { break };
        let due = first_at + iv * n;
        done = due;
        n += 1;
        out_text.push_str(&tok);
        let stop_at = find_stop(&out_text, tok.len(), stops, max_stop);
        let piece_end = stop_at.unwrap_or(out_text.len());
        if piece_end > emitted {
            pieces.push((due, out_text[emitted..piece_end].to_string(), n));
        }
        emitted = piece_end;
        if stop_at.is_some() {
            break;
        }
    }
    Emitted {
        pieces,
        generated: n,
        length,
        done,
    }
}

fn ms(d: Duration) -> f64 {
    d.as_secs_f64() * 1e3
}

impl VirtualModel {
    /// A model with `cfg`'s draws and rates (its address and faults are not used).
    pub fn new(cfg: SyntheticConfig, oracle: Arc<dyn Oracle>) -> Result<Self, ServeError> {
        cfg.validate()?;
        Ok(VirtualModel {
            cfg,
            oracle,
            cache: VecDeque::new(),
            speed: SpeedEstimator::default(),
        })
    }

    /// The live speed estimate, fed as a session's would be.
    pub fn speed(&self) -> SpeedEstimator {
        self.speed.clone()
    }

    fn interval(&self) -> Duration {
        let r = self.cfg.tokens_per_s;
        if r > 0.0 && r.is_finite() {
            Duration::from_secs_f64(1.0 / r)
        } else {
            Duration::ZERO
        }
    }

    /// The draws for `prompt`; `allowed`: the answer texts a constraint permits.
    fn draw(
        &self,
        prompt: &str,
        req: &ThinkRequest,
        allowed: Option<&[String]>,
    ) -> Result<Gen, ThinkError> {
        plan_request(
            &self.cfg,
            &*self.oracle,
            prompt,
            None,
            req.sampling.seed.unwrap_or(0),
            allowed,
        )
        .map_err(|e| ThinkError::BadRequest {
            phase: Phase::Thinking,
            error: super::unreadable_prompt(&e),
        })
    }

    /// The thought `req` gets on the portable path, cut `cut_after` the request's start
    /// if it is still thinking then (a cut in the answer phase is a no-op, as a
    /// [`crate::Cutter`]'s is); the model then remembers it ([`VirtualModel::commit`]).
    pub fn think(
        &mut self,
        req: &ThinkRequest,
        cut_after: Option<Duration>,
    ) -> Result<VirtualThought, ThinkError> {
        let t = self.compute(req, cut_after)?;
        self.commit(&t);
        Ok(t)
    }

    /// Makes the model remember `t` as if it had happened: its prompts enter the prefix
    /// cache, its speed sample the estimator. A thought computed again with a cut
    /// ([`VirtualModel::compute`]) is committed once, in its final form.
    pub fn commit(&mut self, t: &VirtualThought) {
        for p in &t.prompts {
            push_cache(&mut self.cache, p);
        }
        if let Some((tokens, decode, first)) = t.speed_sample {
            self.speed.record(tokens, decode, Some(first));
        }
        // The waits for a first token, as the session records them: the thought's (all of
        // its wait when cut before a token) and the answer request's.
        let tl = &t.timeline;
        if t.outcome.stop_reason == StopReason::NoThinking {
            if let Some(f) = tl.answer.first() {
                self.speed.record_first_token_wait(*f);
            }
        } else {
            let thought = tl.thinking.first().copied().unwrap_or_else(|| {
                Duration::from_secs_f64(t.outcome.timings.thinking_ms.max(0.0) / 1e3)
            });
            self.speed.record_first_token_wait(thought);
            if let Some(f) = tl.answer.first() {
                self.speed
                    .record_first_token_wait(f.saturating_sub(tl.thinking_done));
            }
        }
    }

    /// The thought `req` would get (see [`VirtualModel::think`]), without remembering
    /// it.
    pub fn compute(
        &self,
        req: &ThinkRequest,
        cut_after: Option<Duration>,
    ) -> Result<VirtualThought, ThinkError> {
        let mut cache = self.cache.clone();
        let mut prompts = Vec::new();
        let mut speed_sample = None;
        if req.thinking && req.hard_budget == 0 {
            return Err(ThinkError::InvalidRequest("hard budget must be > 0".into()));
        }
        if req.c_output == 0 {
            return Err(ThinkError::InvalidRequest("c_output must be > 0".into()));
        }
        if let Some(i) = req.answer_choices.iter().position(|c| c.trim().is_empty()) {
            return Err(ThinkError::InvalidRequest(format!(
                "answer_choices[{i}] is empty"
            )));
        }
        let iv = self.interval();
        let mut out = ThinkOutcome::empty(req, ThinkEnd::Portable);
        out.token_source = TokenSource::Usage;
        let mut tl = VirtualTimeline::default();
        if !req.thinking {
            let (first, end) = self.answer(
                req,
                &req.prompt,
                Duration::ZERO,
                &mut out,
                &mut tl,
                &mut cache,
                &mut prompts,
            )?;
            out.token_source = TokenSource::Chunks;
            if let Some(f) = first {
                out.timings.ttft_ms = Some(ms(f));
            }
            out.timings.total_ms = ms(end);
            tl.end = end;
            return finish(out, tl, prompts, speed_sample);
        }

        let d = &req.delimiters;
        let g = self.draw(&req.prompt, req, None)?;
        let first_at = time_to_first_token(&self.cfg, &mut cache, &req.prompt);
        prompts.push(req.prompt.clone());
        let e = emit(
            &g,
            req.hard_budget,
            std::slice::from_ref(&d.think_end),
            first_at,
            iv,
        );
        let cut = cut_after.filter(|c| *c < e.done);
        let received: Vec<&(Duration, String, u32)> = match cut {
            Some(c) => e.pieces.iter().filter(|(at, _, _)| *at <= c).collect(),
            None => e.pieces.iter().collect(),
        };
        for (at, text, _) in &received {
            out.thinking.push_str(text);
            tl.thinking.push(*at);
        }
        out.thinking_chunks = received.len() as u32;
        let first = received.first().map(|(at, _, _)| *at);
        let last = received.last().map(|(at, _, _)| *at);
        let (reason, cut_sentence, done, usage) = match cut {
            // Each chunk carries the running usage: the last one received counts.
            Some(c) => {
                let usage = received.last().map_or(0, |(_, _, n)| *n);
                out.timings.cut_latency_us = Some(0.0);
                out.ended_by = EndedBy::Client;
                (StopReason::Cut, true, c, usage)
            }
            None if e.length => (StopReason::HardBudget, true, e.done, e.generated),
            None => (StopReason::Natural, false, e.done, e.generated),
        };
        if reason == StopReason::HardBudget {
            out.ended_by = EndedBy::Client;
        }
        out.stop_reason = reason;
        out.thinking_tokens = usage;
        out.timings.ttft_ms = first.map(ms);
        // A cut ends the thinking phase at the cut; otherwise at its last chunk.
        out.timings.thinking_ms = ms(match cut {
            Some(c) => c,
            None => last.unwrap_or(done),
        });
        if let (Some(a), Some(b)) = (first, last)
            && out.thinking_tokens >= 2
            && b > a
        {
            out.tokens_per_s = Some(f64::from(out.thinking_tokens - 1) / (b - a).as_secs_f64());
            speed_sample = Some((out.thinking_tokens, b - a, a));
        }
        tl.thinking_done = done;
        let mut prompt2 = String::with_capacity(req.prompt.len() + out.thinking.len() + 200);
        prompt2.push_str(&req.prompt);
        prompt2.push_str(&out.thinking);
        prompt2.push_str(&Template::close_thought(d, cut_sentence));
        let (first_answer, end) = self.answer(
            req,
            &prompt2,
            done,
            &mut out,
            &mut tl,
            &mut cache,
            &mut prompts,
        )?;
        if let Some(f) = first_answer {
            out.timings.cut_to_first_answer_token_ms = Some(ms(f.saturating_sub(done)));
        }
        out.timings.total_ms = ms(end);
        tl.end = end;
        finish(out, tl, prompts, speed_sample)
    }

    /// The portable answer request, started at `start`: returns its first chunk's and its
    /// end's offsets.
    #[allow(clippy::too_many_arguments)] // one request's inputs and the outputs it adds to
    fn answer(
        &self,
        req: &ThinkRequest,
        prompt: &str,
        start: Duration,
        out: &mut ThinkOutcome,
        tl: &mut VirtualTimeline,
        cache: &mut VecDeque<String>,
        prompts: &mut Vec<String>,
    ) -> Result<(Option<Duration>, Duration), ThinkError> {
        let with_prefix = format!("{prompt}{}", req.answer_prefix);
        out.answer.push_str(&req.answer_prefix);
        // As the answer request of a vLLM-dialect session (the executive's against the
        // synthetic server): the choices after the prompt's answer prefix.
        let allowed = (!req.answer_choices.is_empty()).then(|| {
            out.answer_constraint = Some(ConstraintField::StructuredOutputsChoice);
            answer_texts(&req.answer_choices, &req.answer_prefix, true)
        });
        let g = self
            .draw(&with_prefix, req, allowed.as_deref())
            .map_err(|e| match e {
                ThinkError::BadRequest { error, .. } => ThinkError::BadRequest {
                    phase: Phase::Answer,
                    error,
                },
                e => e,
            })?;
        let first_at = start + time_to_first_token(&self.cfg, cache, &with_prefix);
        prompts.push(with_prefix.clone());
        let e = emit(
            &g,
            req.c_output,
            &req.answer_stop,
            first_at,
            self.interval(),
        );
        for (at, text, _) in &e.pieces {
            out.answer.push_str(text);
            tl.answer.push(*at);
        }
        out.answer_tokens = e.generated;
        let end = if e.generated > 0 { e.done } else { first_at };
        let first = e.pieces.first().map(|(at, _, _)| *at);
        out.timings.answer_ms = ms(e.pieces.last().map_or(start, |(at, _, _)| *at) - start);
        Ok((first, end))
    }
}

fn finish(
    out: ThinkOutcome,
    timeline: VirtualTimeline,
    prompts: Vec<String>,
    speed_sample: Option<(u32, Duration, Duration)>,
) -> Result<VirtualThought, ThinkError> {
    if out.answer.trim().is_empty() {
        return Err(ThinkError::EmptyAnswer);
    }
    Ok(VirtualThought {
        outcome: out,
        timeline,
        prompts,
        speed_sample,
    })
}
