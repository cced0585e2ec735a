//! The synthetic reasoning model: deterministic draws, wanted thinking length, soft-budget
//! compliance, and the answer's correctness as a function of the thinking it got.
//! See `llm-bridge/SYNTHETIC.md` for the model and its calibration.

use super::SyntheticConfig;

/// SplitMix64: small, fast, good enough for simulation draws; deterministic.
#[derive(Debug, Clone)]
pub(crate) struct Rng(u64);

impl Rng {
    pub fn new(seed: u64) -> Self {
        Self(seed)
    }

    pub fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }

    /// Uniform in [0, 1).
    pub fn unit(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 / (1u64 << 53) as f64
    }

    /// Standard normal (Box-Muller).
    pub fn normal(&mut self) -> f64 {
        let u1 = self.unit().max(1e-300);
        let u2 = self.unit();
        (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
    }

    pub fn below(&mut self, n: usize) -> usize {
        if n == 0 {
            0
        } else {
            (self.next_u64() % n as u64) as usize
        }
    }
}

/// FNV-1a, 64 bit.
pub(crate) fn fnv(bytes: &[u8]) -> u64 {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for &b in bytes {
        h ^= u64::from(b);
        h = h.wrapping_mul(0x0000_0100_0000_01b3);
    }
    h
}

/// The words the synthetic model thinks in; one word is one token. None of them occurs in
/// the early-stopping sentence, so counting them in a prompt counts thinking tokens.
pub(crate) const VOCAB: [&str; 32] = [
    "state", "goal", "needs", "station", "item", "then", "next", "so", "check", "because",
    "before", "after", "move", "first", "option", "holding", "empty", "clear", "order", "step",
    "which", "means", "also", "if", "we", "can", "must", "plan", "it", "is", "top", "cook",
];

/// Thinking token number `i` (0-based) of the thought with `base` seed.
pub(crate) fn think_token(base: u64, i: u32) -> &'static str {
    let mut r = Rng::new(base ^ (u64::from(i).wrapping_mul(0xA24B_AED4_963E_E407)));
    VOCAB[r.below(VOCAB.len())]
}

/// Counts synthetic thinking tokens in `text`.
pub(crate) fn count_think_tokens(text: &str) -> u32 {
    text.split_whitespace()
        .filter(|w| VOCAB.contains(w))
        .count() as u32
}

/// A soft budget stated in the prompt: the first number followed by `tokens` on a line
/// that mentions `budget` (case-insensitive), e.g. "Thinking budget: 300 tokens" or
/// "Think within a budget of 300 tokens.".
pub(crate) fn soft_budget_in(prompt: &str) -> Option<u32> {
    for line in prompt.lines() {
        let lower = line.to_ascii_lowercase();
        if !lower.contains("budget") {
            continue;
        }
        let words: Vec<&str> = lower
            .split(|c: char| !c.is_ascii_alphanumeric())
            .filter(|w| !w.is_empty())
            .collect();
        for pair in words.windows(2) {
            if pair[1] == "tokens"
                && let Ok(n) = pair[0].parse::<u32>()
            {
                return Some(n);
            }
        }
    }
    None
}

/// The per-step draws of one prompt.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct StepPlan {
    /// Thinking length the model wants without any budget.
    pub wanted: u32,
    /// Thinking length after (weak) compliance with the soft budget.
    pub length: u32,
    /// The soft budget found in the prompt.
    pub soft_budget: Option<u32>,
}

pub(crate) fn plan_step(cfg: &SyntheticConfig, base: u64, user: &str) -> StepPlan {
    let mut r = Rng::new(base ^ 0x5eed);
    let wanted = (cfg.think_median_tokens * (cfg.think_sigma * r.normal()).exp())
        .clamp(1.0, cfg.think_max_tokens);
    let soft = soft_budget_in(user);
    let length = match soft {
        Some(b) if b > 0 => {
            // Weak compliance: geometric interpolation between the wish and the budget,
            // with multiplicative noise.
            let c = cfg.soft_compliance.clamp(0.0, 1.0);
            let noise = (cfg.soft_noise_sigma * r.normal()).exp();
            (f64::from(b).powf(c) * wanted.powf(1.0 - c) * noise).clamp(1.0, cfg.think_max_tokens)
        }
        _ => wanted,
    };
    StepPlan {
        wanted: wanted.round() as u32,
        length: length.round().max(1.0) as u32,
        soft_budget: soft,
    }
}

/// Length of a visible thought (a request whose answer opens with `Thought:`): lognormal
/// around `thought_median_tokens` with `think_sigma`, clamped to [1, `think_max_tokens`].
pub(crate) fn thought_length(cfg: &SyntheticConfig, base: u64) -> u32 {
    let mut r = Rng::new(base ^ 0x7407_7407);
    (cfg.thought_median_tokens * (cfg.think_sigma * r.normal()).exp())
        .clamp(1.0, cfg.think_max_tokens)
        .round() as u32
}

/// How likely an answer is right after `t` thinking tokens, in a state of a given
/// hardness: p(t) = (p_floor + (p_ceil - p_floor) (1 - exp(-t / tau_s))) exp(-t / T_o),
/// where tau_s = tau e^(sigma_d z) is the state's own scale (z ~ N(0, 1), drawn from the
/// state: [`state_hardness`]) and T_o is `overthink_tokens` (no decline when `None`).
///
/// The hardness is why the DBA's extra budget after a failure can pay: a state the model
/// got wrong is likely a hard one, and an invalid answer leaves the episode in it. The
/// decline is the "overthinking" of long thoughts (a reasoning model that runs on past
/// the point of deciding drifts), which the paper's figures show: 14 % with thinking cut
/// at 2,400 tokens, 6 % with none cut (about 4,800 per step).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SuccessCurve {
    /// Probability of the right answer with no thinking.
    pub p_floor: f64,
    /// Probability of the right answer with unlimited thinking, before the decline.
    pub p_ceil: f64,
    /// Thinking tokens for (1 - 1/e) of the way from `p_floor` to `p_ceil` in a state of
    /// median hardness.
    pub tau_tokens: f64,
    /// Log-standard deviation of a state's own tau around `tau_tokens` (0: every state
    /// alike).
    pub difficulty_sigma: f64,
    /// Scale of the decline with long thoughts, tokens (`None`: no decline).
    pub overthink_tokens: Option<f64>,
}

/// Nodes of the hardness average: the midpoints of 32 equal-probability slices of
/// N(0, 1), so the mean over them is E_z[p] up to the quadrature's error.
const HARDNESS_NODES: usize = 32;

impl SuccessCurve {
    /// p(t) in a state of hardness `z` (standard normal; 0 is the median state).
    pub fn p(&self, t: u32, z: f64) -> f64 {
        let tau = (self.tau_tokens * (self.difficulty_sigma * z).exp()).max(1e-9);
        let t = f64::from(t);
        let rise = self.p_floor + (self.p_ceil - self.p_floor) * (1.0 - (-t / tau).exp());
        match self.overthink_tokens {
            Some(o) if o > 0.0 => rise * (-t / o).exp(),
            _ => rise,
        }
    }

    /// p(t) averaged over the hardness of states: the rate a random state is answered
    /// right after `t` tokens.
    pub fn mean_p(&self, t: u32) -> f64 {
        if self.difficulty_sigma == 0.0 {
            return self.p(t, 0.0);
        }
        hardness_nodes().iter().map(|&z| self.p(t, z)).sum::<f64>() / HARDNESS_NODES as f64
    }
}

impl SuccessCurve {
    /// dp/dt at `t` tokens in a state of hardness `z`.
    fn slope(&self, t: f64, z: f64) -> f64 {
        let tau = (self.tau_tokens * (self.difficulty_sigma * z).exp()).max(1e-9);
        let rise_slope = (self.p_ceil - self.p_floor) / tau * (-t / tau).exp();
        match self.overthink_tokens {
            Some(o) if o > 0.0 => {
                let rise = self.p_floor + (self.p_ceil - self.p_floor) * (1.0 - (-t / tau).exp());
                (-t / o).exp() * (rise_slope - rise / o)
            }
            _ => rise_slope,
        }
    }

    /// The thinking length that maximises p(t, z) - `price` t, at most `max_tokens`:
    /// where the slope falls to the price (the slope only falls up to p's peak, so
    /// bisection finds it), 0 where even the first token is worth less.
    pub fn optimal_tokens(&self, price: f64, z: f64, max_tokens: f64) -> f64 {
        if self.slope(0.0, z) <= price {
            return 0.0;
        }
        if self.slope(max_tokens, z) >= price.max(0.0) {
            return max_tokens;
        }
        // The slope at `hi` is below the price or p has passed its peak there.
        let (mut lo, mut hi) = (0.0, max_tokens);
        for _ in 0..80 {
            let mid = 0.5 * (lo + hi);
            if self.slope(mid, z) > price.max(0.0) {
                lo = mid;
            } else {
                hi = mid;
            }
        }
        0.5 * (lo + hi)
    }
}

/// How the model decides how long to think, when not by its own wish and the prompt's
/// soft budget: an analysis tool (`pace eval calibrate --only bound`), never a fitted
/// behaviour. The hard budget still cuts.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(tag = "rule", rename_all = "kebab-case", deny_unknown_fields)]
pub enum ThinkingRule {
    /// The same length in every state.
    Uniform {
        /// Tokens per thought.
        tokens: f64,
    },
    /// The length that spends `mean_tokens` (over the hardness of states) where it raises
    /// p most: every state thinks until p's slope falls to one price, so an allocator that
    /// knew each state's hardness could not do better with the same mean.
    HardnessOptimal {
        /// Mean tokens per thought over states (at most: a curve that saturates sooner
        /// spends less).
        mean_tokens: f64,
    },
}

impl ThinkingRule {
    /// Why the rule cannot be followed, if it cannot.
    pub fn validate(&self) -> Result<(), String> {
        let (name, v) = match *self {
            Self::Uniform { tokens } => ("tokens", tokens),
            Self::HardnessOptimal { mean_tokens } => ("mean_tokens", mean_tokens),
        };
        // An infinite mean: every state thinks to p's peak (the ceiling).
        if v >= 0.0 && (v.is_finite() || matches!(self, Self::HardnessOptimal { .. })) {
            Ok(())
        } else {
            Err(format!("thinking_rule.{name} must be >= 0 (got {v})"))
        }
    }
}

/// A [`ThinkingRule`] resolved against a success curve: the hardness-optimal rule's
/// price, found once.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RuledThinking {
    /// The rule.
    pub rule: ThinkingRule,
    /// The marginal value of a token at which every state stops (hardness-optimal).
    pub price: f64,
    /// Upper clamp of a thought.
    pub max_tokens: f64,
}

impl RuledThinking {
    /// Resolves `rule` on `curve`: bisection on the log of the price until the mean
    /// length over the hardness nodes is the rule's mean (price 0, every state at its
    /// peak, when the mean asks for more than that).
    pub fn new(rule: ThinkingRule, curve: &SuccessCurve, max_tokens: f64) -> Self {
        let mut r = Self {
            rule,
            price: 0.0,
            max_tokens,
        };
        if let ThinkingRule::HardnessOptimal { mean_tokens } = rule {
            r.price = optimal_price(curve, mean_tokens, max_tokens);
        }
        r
    }

    /// The thought's length in a state of hardness `z`.
    pub fn tokens(&self, curve: &SuccessCurve, z: f64) -> f64 {
        match self.rule {
            ThinkingRule::Uniform { tokens } => tokens.min(self.max_tokens),
            ThinkingRule::HardnessOptimal { .. } => {
                curve.optimal_tokens(self.price, z, self.max_tokens)
            }
        }
    }
}

/// The hardness-optimal rule's price, remembered: every episode's config resolves the
/// rule again, and one resolution costs tens of milliseconds.
fn optimal_price(curve: &SuccessCurve, mean_tokens: f64, max_tokens: f64) -> f64 {
    type Key = [u64; 7];
    static RESOLVED: std::sync::Mutex<Vec<(Key, f64)>> = std::sync::Mutex::new(Vec::new());
    let key: Key = [
        curve.p_floor.to_bits(),
        curve.p_ceil.to_bits(),
        curve.tau_tokens.to_bits(),
        curve.difficulty_sigma.to_bits(),
        curve.overthink_tokens.unwrap_or(f64::NAN).to_bits(),
        mean_tokens.to_bits(),
        max_tokens.to_bits(),
    ];
    let seen = |v: &Vec<(Key, f64)>| v.iter().find(|(k, _)| *k == key).map(|(_, p)| *p);
    if let Some(p) = seen(&RESOLVED.lock().unwrap_or_else(|e| e.into_inner())) {
        return p;
    }
    let price = resolve_price(curve, mean_tokens, max_tokens);
    let mut v = RESOLVED.lock().unwrap_or_else(|e| e.into_inner());
    if v.len() >= 64 {
        v.clear();
    }
    v.push((key, price));
    price
}

/// Bisection on the log of the price until the mean length over the hardness nodes is
/// `mean_tokens`; 0 (every state at its peak) when the mean asks for more than that.
fn resolve_price(curve: &SuccessCurve, mean_tokens: f64, max_tokens: f64) -> f64 {
    let nodes: &[f64] = if curve.difficulty_sigma == 0.0 {
        &[0.0]
    } else {
        hardness_nodes()
    };
    let mean_at = |price: f64| {
        nodes
            .iter()
            .map(|&z| curve.optimal_tokens(price, z, max_tokens))
            .sum::<f64>()
            / nodes.len() as f64
    };
    if mean_at(0.0) <= mean_tokens {
        return 0.0;
    }
    // The mean length falls as the price rises.
    let (mut lo, mut hi) = (-40.0_f64, 2.0_f64);
    for _ in 0..100 {
        let mid = 0.5 * (lo + hi);
        if mean_at(mid.exp()) > mean_tokens {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    (0.5 * (lo + hi)).exp()
}

fn hardness_nodes() -> &'static [f64; HARDNESS_NODES] {
    use statrs::distribution::{ContinuousCDF, Normal};
    static NODES: std::sync::OnceLock<[f64; HARDNESS_NODES]> = std::sync::OnceLock::new();
    NODES.get_or_init(|| {
        let n = Normal::standard();
        std::array::from_fn(|i| n.inverse_cdf((i as f64 + 0.5) / HARDNESS_NODES as f64))
    })
}

/// The hardness z ~ N(0, 1) of the state an oracle reply describes (its right action and
/// valid actions, not the history), so a state keeps its hardness across retries; `seed`
/// (the model's) draws another assignment.
pub(crate) fn state_hardness(seed: u64, best: &str, valid: &[String]) -> f64 {
    let mut h = fnv(best.as_bytes());
    for a in valid {
        h = h.rotate_left(5) ^ fnv(a.as_bytes());
    }
    Rng::new(h ^ seed.wrapping_mul(0xD1B5_4A32_D192_ED03) ^ 0xd1ff).normal()
}

/// Probability of the right answer after `t` thinking tokens in a state of hardness `z`.
pub(crate) fn p_correct(cfg: &SyntheticConfig, t: u32, z: f64) -> f64 {
    cfg.success_curve().p(t, z)
}

/// What the model answers.
#[derive(Debug, Clone, PartialEq, Eq)]
pub(crate) enum Choice {
    Right(String),
    WrongValid(String),
    Invalid(String),
}

impl Choice {
    pub fn action(&self) -> &str {
        match self {
            Self::Right(a) | Self::WrongValid(a) | Self::Invalid(a) => a,
        }
    }
}

#[cfg(test)]
pub(crate) fn choose(
    cfg: &SyntheticConfig,
    base: u64,
    t: u32,
    best: &str,
    valid: &[String],
) -> Choice {
    choose_with(
        cfg.invalid_share,
        p_correct(cfg, t, 0.0),
        base,
        t,
        best,
        valid,
    )
}

/// The probability of the right answer: `p_direct` for a request that does not think
/// (no thinking block at all; a thinking-mode answer after 0 tokens is `p_floor`), else
/// p(t) in a state of hardness `z`.
pub(crate) fn p_answer(cfg: &SyntheticConfig, thinking: bool, t: u32, z: f64) -> f64 {
    match cfg.p_direct {
        Some(p) if !thinking => p,
        _ => p_correct(cfg, t, z),
    }
}

/// The share of wrong answers that are invalid strings in a state of hardness `z`:
/// logit(share) = logit(`invalid_share`) + `invalid_hardness` z, so with a positive
/// `invalid_hardness` a model lost in a hard state writes an action that does not exist
/// more often than one that nearly knows the state (which picks another valid one). 0
/// (the default): the same share everywhere.
pub(crate) fn invalid_share_at(cfg: &SyntheticConfig, z: f64) -> f64 {
    let s = cfg.invalid_share;
    if cfg.invalid_hardness == 0.0 || s <= 0.0 || s >= 1.0 {
        return s;
    }
    let x = (s / (1.0 - s)).ln() + cfg.invalid_hardness * z;
    1.0 / (1.0 + (-x).exp())
}

/// [`choose`] with the probability of the right answer given, and the share of wrong
/// answers that are invalid strings ([`invalid_share_at`]).
pub(crate) fn choose_with(
    invalid_share: f64,
    p: f64,
    base: u64,
    t: u32,
    best: &str,
    valid: &[String],
) -> Choice {
    let mut r = Rng::new(base ^ u64::from(t).wrapping_mul(0xD6E8_FEB8_6659_FD93) ^ 0xa45e);
    if r.unit() < p {
        return Choice::Right(best.to_string());
    }
    let others: Vec<&String> = valid.iter().filter(|a| a.as_str() != best).collect();
    if others.is_empty() || r.unit() < invalid_share {
        // An invalid string: a plausible-looking action that is not in the list.
        let verbs = ["juggle", "teleport", "pick", "place"];
        let v = verbs[r.below(verbs.len())];
        let s = format!("{v}(robot1, nothing{})", r.below(10));
        if valid.contains(&s) {
            return Choice::Invalid("do nothing".into());
        }
        return Choice::Invalid(s);
    }
    Choice::WrongValid(others[r.below(others.len())].clone())
}

/// Which of `allowed` (the actions an answer constraint permits) the model answers:
/// [`choose_with`] over them, with the right action where it is allowed; an answer
/// outside them (an invalid string, or the right action when it is not allowed) becomes
/// another allowed action, drawn with its own seed. `allowed` must not be empty.
pub(crate) fn choose_allowed(
    invalid_share: f64,
    p: f64,
    base: u64,
    t: u32,
    best: &str,
    allowed: &[String],
) -> usize {
    let c = choose_with(invalid_share, p, base, t, best, allowed);
    if let Some(i) = allowed.iter().position(|a| a == c.action()) {
        return i;
    }
    let others: Vec<usize> = (0..allowed.len()).filter(|&i| allowed[i] != best).collect();
    let mut r = Rng::new(base ^ u64::from(t).wrapping_mul(0xC2B2_AE3D_27D4_EB4F) ^ 0xc4015e);
    match others.len() {
        0 => 0,
        n => others[r.below(n)],
    }
}

/// What the model answers to a plan request after `t` thinking tokens: every step of the
/// oracle's plan drawn as one answer ([`choose`]) with its own seed, so each action is
/// kept with probability p(t) and otherwise replaced by an invalid string (share
/// `invalid_share`) or by another valid action of the state the plan predicts there. The
/// later steps stay the oracle's: the model gets no feedback.
pub(crate) fn choose_plan(
    cfg: &SyntheticConfig,
    p: f64,
    base: u64,
    t: u32,
    steps: &[crate::oracle::PlanStep],
) -> Vec<Choice> {
    steps
        .iter()
        .enumerate()
        .map(|(i, s)| {
            let seed = base ^ (i as u64 + 1).wrapping_mul(0x9FB2_1C65_1E98_DF25);
            choose_with(cfg.invalid_share, p, seed, t, &s.action, &s.valid_actions)
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn hard_states_answer_invalid_more_often_when_asked_to() {
        let mut cfg = SyntheticConfig::default();
        assert_eq!(invalid_share_at(&cfg, 2.0), cfg.invalid_share);
        cfg.invalid_hardness = 1.5;
        let (easy, median, hard) = (
            invalid_share_at(&cfg, -1.0),
            invalid_share_at(&cfg, 0.0),
            invalid_share_at(&cfg, 1.0),
        );
        assert!((median - cfg.invalid_share).abs() < 1e-12);
        assert!(easy < median && median < hard, "{easy} {median} {hard}");
        // sigmoid(logit(0.25) + 1.5) = sigmoid(ln(1/3) + 1.5) = 0.5990.
        assert!((hard - 0.599_021_026_963_842_6).abs() < 1e-9, "{hard}");
        // Always answers invalid or never: no hardness changes that.
        cfg.invalid_share = 1.0;
        assert_eq!(invalid_share_at(&cfg, -3.0), 1.0);
        cfg.invalid_share = 0.0;
        assert_eq!(invalid_share_at(&cfg, 3.0), 0.0);
    }

    fn hard_curve() -> SuccessCurve {
        // The `paper` profile's curve, rounded.
        SuccessCurve {
            p_floor: 0.0002,
            p_ceil: 0.528,
            tau_tokens: 42.5,
            difficulty_sigma: 1.5,
            overthink_tokens: Some(76_836.0),
        }
    }

    #[test]
    fn the_hardness_optimal_rule_spends_its_mean_where_p_rises_most() {
        let c = hard_curve();
        let nodes = hardness_nodes();
        let mean_p = |lengths: &dyn Fn(f64) -> f64| {
            nodes
                .iter()
                .map(|&z| c.p(lengths(z).round() as u32, z))
                .sum::<f64>()
                / nodes.len() as f64
        };
        let spent_by = |r: &RuledThinking| {
            nodes.iter().map(|&z| r.tokens(&c, z)).sum::<f64>() / nodes.len() as f64
        };
        let peak = RuledThinking::new(
            ThinkingRule::HardnessOptimal {
                mean_tokens: f64::INFINITY,
            },
            &c,
            32_768.0,
        );
        let peak_mean = spent_by(&peak);
        for mean in [30.0, 100.0, 360.0, 1440.0] {
            let r = RuledThinking::new(
                ThinkingRule::HardnessOptimal { mean_tokens: mean },
                &c,
                32_768.0,
            );
            // A mean past every state's peak is not spent: more would lower p.
            let expected = mean.min(peak_mean);
            let spent = spent_by(&r);
            assert!(
                (spent - expected).abs() < 1e-3 * expected,
                "{mean}: {spent}"
            );
            assert_eq!(r.price == 0.0, mean >= peak_mean, "{mean}");
            // Every state that thinks stops where the slope is the price.
            for &z in nodes.iter() {
                let t = r.tokens(&c, z);
                if t > 0.0 {
                    assert!(
                        (c.slope(t, z) - r.price).abs() < 1e-6 * r.price.max(1e-6),
                        "{z}"
                    );
                } else {
                    assert!(c.slope(0.0, z) <= r.price);
                }
            }
            // Knowing the hardness beats thinking the same everywhere.
            let uniform = RuledThinking::new(ThinkingRule::Uniform { tokens: mean }, &c, 32_768.0);
            assert_eq!(uniform.tokens(&c, 2.0), mean);
            let (opt, uni) = (
                mean_p(&|z| r.tokens(&c, z)),
                mean_p(&|z| uniform.tokens(&c, z)),
            );
            assert!(opt > uni, "{mean}: {opt} <= {uni}");
        }
        // An unbounded mean: every state thinks to p's peak, where the slope is 0.
        assert_eq!(peak.price, 0.0);
        for z in [-2.0, 0.0, 2.0] {
            let t = peak.tokens(&c, z);
            assert!(c.p(t as u32, z) >= c.p((t * 0.9) as u32, z), "{z}");
            assert!(c.p(t as u32, z) >= c.p((t * 1.1) as u32, z), "{z}");
        }
        assert!(
            ThinkingRule::Uniform {
                tokens: f64::INFINITY
            }
            .validate()
            .is_err()
        );
        assert!(
            ThinkingRule::HardnessOptimal { mean_tokens: -1.0 }
                .validate()
                .is_err()
        );
    }

    #[test]
    fn soft_budget_is_read_from_budget_lines() {
        assert_eq!(
            soft_budget_in("x\nThinking budget: 300 tokens\n"),
            Some(300)
        );
        assert_eq!(
            soft_budget_in("Think within a budget of 64 tokens."),
            Some(64)
        );
        assert_eq!(soft_budget_in("I have 300 tokens"), None);
    }

    #[test]
    fn draws_are_deterministic_and_compliance_is_weak() {
        let cfg = SyntheticConfig::default();
        let a = plan_step(&cfg, 42, "no budget");
        assert_eq!(a, plan_step(&cfg, 42, "no budget"));
        assert_eq!(a.wanted, a.length);
        // Average over many prompts: a budget pulls the length towards it, but not all the way.
        let (mut sum_free, mut sum_b) = (0.0, 0.0);
        for i in 0..2000u64 {
            sum_free += f64::from(plan_step(&cfg, i, "x").length);
            sum_b += f64::from(plan_step(&cfg, i, "budget: 100 tokens").length);
        }
        let (free, budget) = (sum_free / 2000.0, sum_b / 2000.0);
        assert!(budget < free * 0.5, "budget {budget} free {free}");
        assert!(budget > 150.0, "compliance is weak: mean {budget}");
        // Mean wanted length matches the calibration target within 10%.
        let target = cfg.think_median_tokens * (cfg.think_sigma.powi(2) / 2.0).exp();
        assert!(
            (free - target).abs() / target < 0.1,
            "mean {free} target {target}"
        );
    }

    fn plan_of(n: usize) -> Vec<crate::oracle::PlanStep> {
        (0..n)
            .map(|i| crate::oracle::PlanStep {
                action: format!("step{i}"),
                valid_actions: vec![format!("step{i}"), format!("other{i}"), "wait".into()],
            })
            .collect()
    }

    #[test]
    fn a_perfect_model_answers_the_oracle_plan_exactly() {
        let cfg = SyntheticConfig {
            p_floor: 1.0,
            p_ceil: 1.0,
            ..SyntheticConfig::default()
        };
        let plan = plan_of(40);
        for base in 0..50u64 {
            let c = choose_plan(&cfg, 1.0, base, 0, &plan);
            let actions: Vec<&str> = c.iter().map(Choice::action).collect();
            let oracle: Vec<&str> = plan.iter().map(|s| s.action.as_str()).collect();
            assert_eq!(actions, oracle);
            assert!(c.iter().all(|c| matches!(c, Choice::Right(_))));
        }
    }

    #[test]
    fn a_request_without_thinking_uses_p_direct() {
        let cfg = SyntheticConfig {
            p_direct: Some(0.9),
            ..SyntheticConfig::default()
        };
        assert_eq!(p_answer(&cfg, false, 0, 0.0), 0.9);
        assert_eq!(p_answer(&cfg, true, 0, 0.0), cfg.p_floor);
        assert_eq!(p_answer(&cfg, true, 500, 0.0), p_correct(&cfg, 500, 0.0));
        let unset = SyntheticConfig::default();
        assert_eq!(p_answer(&unset, false, 0, 0.0), unset.p_floor);
    }

    #[test]
    fn plan_actions_are_replaced_per_step_deterministically() {
        let cfg = SyntheticConfig::default();
        let plan = plan_of(400);
        let c = choose_plan(&cfg, p_correct(&cfg, 0, 0.0), 7, 0, &plan);
        assert_eq!(
            c,
            choose_plan(&cfg, p_correct(&cfg, 0, 0.0), 7, 0, &plan),
            "deterministic"
        );
        assert_ne!(
            c,
            choose_plan(&cfg, p_correct(&cfg, 0, 0.0), 8, 0, &plan),
            "seeded"
        );
        assert_eq!(c.len(), plan.len());
        let kept = c.iter().filter(|c| matches!(c, Choice::Right(_))).count() as f64;
        let p = p_correct(&cfg, 0, 0.0);
        assert!((kept / 400.0 - p).abs() < 0.08, "kept {kept} of 400, p {p}");
        let (mut valid, mut invalid) = (0, 0);
        for (choice, step) in c.iter().zip(&plan) {
            match choice {
                Choice::Right(a) => assert_eq!(a, &step.action),
                // Another valid action of the state the plan predicts at that step.
                Choice::WrongValid(a) => {
                    assert!(step.valid_actions.contains(a) && a != &step.action);
                    valid += 1;
                }
                Choice::Invalid(a) => {
                    assert!(!step.valid_actions.contains(a));
                    invalid += 1;
                }
            }
        }
        assert!(
            valid > invalid && invalid > 0,
            "{valid} valid, {invalid} invalid"
        );
        // More thinking keeps more of the plan.
        let kept_after = |t: u32| {
            choose_plan(&cfg, p_correct(&cfg, t, 0.0), 7, t, &plan)
                .iter()
                .filter(|c| matches!(c, Choice::Right(_)))
                .count()
        };
        assert!(kept_after(4000) > kept_after(0));
    }

    #[test]
    fn more_thinking_is_more_often_right() {
        let cfg = SyntheticConfig::default();
        assert!(p_correct(&cfg, 0, 0.0) < p_correct(&cfg, 500, 0.0));
        assert!(p_correct(&cfg, 500, 0.0) < p_correct(&cfg, 5000, 0.0));
        let valid = vec!["a".to_string(), "b".to_string(), "c".to_string()];
        let rate = |t: u32| {
            (0..4000u64)
                .filter(|&i| matches!(choose(&cfg, i, t, "a", &valid), Choice::Right(_)))
                .count() as f64
                / 4000.0
        };
        let (lo, hi) = (rate(0), rate(4000));
        assert!((lo - p_correct(&cfg, 0, 0.0)).abs() < 0.03, "{lo}");
        assert!((hi - p_correct(&cfg, 4000, 0.0)).abs() < 0.03, "{hi}");
        let wrong: Vec<Choice> = (0..500u64)
            .map(|i| choose(&cfg, i, 0, "a", &valid))
            .filter(|c| !matches!(c, Choice::Right(_)))
            .collect();
        assert!(wrong.iter().any(|c| matches!(c, Choice::Invalid(_))));
        assert!(
            wrong
                .iter()
                .any(|c| matches!(c, Choice::WrongValid(a) if a != "a"))
        );
        assert_eq!(
            count_think_tokens("state goal Considering the limited time now"),
            2
        );
    }

    fn curve(difficulty_sigma: f64, overthink_tokens: Option<f64>) -> SuccessCurve {
        SuccessCurve {
            p_floor: 0.05,
            p_ceil: 0.6,
            tau_tokens: 200.0,
            difficulty_sigma,
            overthink_tokens,
        }
    }

    #[test]
    fn without_hardness_or_decline_the_curve_is_the_single_exponential() {
        let c = curve(0.0, None);
        assert_eq!(c.p(0, 1.5), 0.05);
        let at_tau = 0.05 + 0.55 * (1.0 - (-1.0f64).exp());
        assert!((c.p(200, 0.0) - at_tau).abs() < 1e-12);
        assert_eq!(c.mean_p(200), c.p(200, 0.0));
    }

    #[test]
    fn a_hard_state_needs_more_thinking_for_the_same_chance() {
        let c = curve(1.0, None);
        assert!(c.p(300, 1.0) < c.p(300, 0.0));
        assert!(c.p(300, 0.0) < c.p(300, -1.0));
        // Every state gets there with enough thinking.
        assert!((c.p(1_000_000, 2.0) - 0.6).abs() < 1e-6);
        // The average over states rises more slowly than the median state's curve.
        assert!(c.mean_p(200) < c.p(200, 0.0));
    }

    #[test]
    fn the_hardness_average_matches_a_monte_carlo_one() {
        let c = curve(1.2, Some(20_000.0));
        let mut r = Rng::new(3);
        for t in [30u32, 300, 2400, 6000] {
            let n = 200_000;
            let mc = (0..n).map(|_| c.p(t, r.normal())).sum::<f64>() / f64::from(n);
            assert!(
                (c.mean_p(t) - mc).abs() < 0.005,
                "t {t}: {} vs {mc}",
                c.mean_p(t)
            );
        }
    }

    #[test]
    fn long_thoughts_decline_past_their_peak() {
        let c = curve(1.0, Some(10_000.0));
        assert!(c.mean_p(2400) > c.mean_p(300));
        assert!(c.mean_p(8000) < c.mean_p(2400));
        let no_decline = curve(1.0, None);
        assert!(c.mean_p(2400) < no_decline.mean_p(2400));
    }

    #[test]
    fn a_state_keeps_its_hardness_and_states_differ() {
        let valid = vec![
            "move(robot1, a, b)".to_string(),
            "stack(robot1, x, y)".to_string(),
        ];
        let z = state_hardness(42, "move(robot1, a, b)", &valid);
        assert_eq!(z, state_hardness(42, "move(robot1, a, b)", &valid));
        assert_ne!(z, state_hardness(43, "move(robot1, a, b)", &valid));
        assert_ne!(z, state_hardness(42, "stack(robot1, x, y)", &valid));
        // Over many states the hardness is a standard normal.
        let zs: Vec<f64> = (0..20_000)
            .map(|i| state_hardness(7, &format!("a{i}"), &valid))
            .collect();
        let mean = zs.iter().sum::<f64>() / zs.len() as f64;
        let var = zs.iter().map(|z| (z - mean).powi(2)).sum::<f64>() / zs.len() as f64;
        assert!(mean.abs() < 0.03, "{mean}");
        assert!((var - 1.0).abs() < 0.05, "{var}");
    }
}
