//! Statistics of an evaluation: what the paper reports over its 100 Robotouille instances.
//!
//! - [`wilson`]: success rate with a Wilson score interval (statsmodels
//!   `proportion_confint(k, n, alpha, method="wilson")`).
//! - [`mean_sd`]: mean ± sample standard deviation of times and steps.
//! - [`mcnemar_exact`], [`mcnemar_paired`]: the exact McNemar test on discordant pairs
//!   (statsmodels `mcnemar(table, exact=True)`).
//! - [`wilcoxon_signed_rank`]: the two-sided paired Wilcoxon signed-rank test, as
//!   `scipy.stats.wilcoxon(x, y)` computes it with its defaults (scipy 1.17).
//! - [`fit_budget_curve`]: the budget-sweep fit `SR(b) = sr_max (1 - exp(-lambda b)) + sr_min`.
//!
//! Bad input is an error ([`StatsError`]), never a panic or a NaN: empty samples, unequal
//! paired lengths, NaN or infinite observations, out-of-range parameters.
//!
//! ```
//! use pace_executive::eval::stats::{
//!     fit_budget_curve, mcnemar_paired, mean_sd, wilcoxon_signed_rank, wilson, PValueMethod,
//! };
//!
//! // 9 successes out of 100 instances, 95% Wilson interval.
//! let ci = wilson(9, 100, 0.95)?;
//! assert!((ci.lo - 0.048072540002565146).abs() < 1e-12);
//! assert!((ci.hi - 0.16226212852716312).abs() < 1e-12);
//!
//! // Two methods on the same 6 instances: exact McNemar on the discordant pairs.
//! let a = [true, true, false, true, false, true];
//! let b = [false, true, false, false, false, false];
//! let m = mcnemar_paired(&a, &b)?;
//! assert_eq!((m.b, m.c), (3, 0));
//! assert!((m.p_value - 0.25).abs() < 1e-12);
//!
//! // Their pipeline times (s): mean ± sd, and the signed-rank test.
//! let ta = [11.2, 9.8, 14.1, 10.4, 12.9, 13.3];
//! let tb = [12.0, 10.9, 14.0, 11.9, 13.5, 15.1];
//! let s = mean_sd(&ta)?;
//! println!("{:.1} ± {:.1} s over {}", s.mean, s.sd, s.n);
//! let w = wilcoxon_signed_rank(&ta, &tb)?;
//! assert_eq!(w.method, PValueMethod::Exact);
//! assert_eq!(w.statistic, 1.0);
//! assert_eq!(w.p_value, 0.0625);
//!
//! // The budget sweep: success rate against the thinking budget (tokens).
//! let sweep = [(30.0, 0.0), (100.0, 0.02), (200.0, 0.06), (300.0, 0.08), (450.0, 0.05),
//!              (600.0, 0.10), (900.0, 0.08), (1200.0, 0.08), (2400.0, 0.14)];
//! let fit = fit_budget_curve(&sweep)?;
//! println!("SR_max {:.3}, lambda {:.2e}, 90% of the gain at {:.0} tokens, RMSE {:.3}",
//!          fit.sr_max, fit.lambda, fit.budget_for_fraction(0.9)?, fit.rmse);
//! # Ok::<(), pace_executive::eval::stats::StatsError>(())
//! ```

use statrs::distribution::{Binomial, ChiSquared, ContinuousCDF, DiscreteCDF, Normal};

/// Everything that can be wrong with the input of this module's functions.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum StatsError {
    /// No observations (an empty sample, or zero trials).
    #[error("no observations")]
    Empty,
    /// Paired samples of different lengths.
    #[error("paired samples differ in length: {left} vs {right}")]
    LengthMismatch {
        /// Length of the first sample.
        left: usize,
        /// Length of the second sample.
        right: usize,
    },
    /// An observation is NaN or infinite.
    #[error("{what}[{index}] is not finite: {value}")]
    NonFinite {
        /// Which input ("x", "y", "budget", ...).
        what: &'static str,
        /// Its index.
        index: usize,
        /// The value.
        value: f64,
    },
    /// More successes than trials.
    #[error("{successes} successes out of {n} trials")]
    SuccessesExceedTrials {
        /// Successes.
        successes: u64,
        /// Trials.
        n: u64,
    },
    /// A parameter outside its domain (a confidence level, a fraction, a weight, a
    /// budget, a lambda bracket).
    #[error("{name} = {value}: expected {expected}")]
    InvalidParameter {
        /// The parameter.
        name: &'static str,
        /// Its value.
        value: f64,
        /// Its domain, in words.
        expected: &'static str,
    },
    /// The exact signed-rank distribution was asked for, but some non-zero |differences|
    /// tie: use [`WilcoxonMethod::Permutation`] (exact given the ties) or `Normal`.
    #[error("the exact Wilcoxon distribution needs distinct non-zero |differences|; they tie")]
    ExactWithTies,
    /// An exact or permutation null distribution was asked for over too many pairs.
    #[error("exact signed-rank distribution over {n} differences (at most {max})")]
    TooLargeForExact {
        /// Non-zero differences.
        n: usize,
        /// The limit, [`MAX_EXACT_N`].
        max: usize,
    },
    /// Too few distinct budgets to fit the curve's parameters.
    #[error(
        "the curve fit needs at least {needed} distinct budgets with positive weight, got {got}"
    )]
    TooFewPoints {
        /// Distinct budgets needed.
        needed: usize,
        /// Distinct budgets given.
        got: usize,
    },
}

/// Pearson's chi-square test that several groups share one success rate.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Homogeneity {
    /// The chi-square statistic.
    pub statistic: f64,
    /// Degrees of freedom: groups - 1.
    pub dof: u64,
    /// P(X >= statistic) for X ~ chi-square(dof).
    pub p: f64,
    /// The pooled success rate.
    pub pooled: f64,
}

/// Pearson's chi-square test of homogeneity on `groups` of (successes, trials): could
/// every group have the same success rate? As scipy `chi2_contingency([[k, n - k], ...],
/// correction=False)`. Needs two groups or more, every one with trials, and a pooled rate
/// strictly between 0 and 1 (else an expected count is zero and the statistic undefined:
/// [`StatsError::InvalidParameter`] on `pooled`).
pub fn homogeneity(groups: &[(u64, u64)]) -> Result<Homogeneity, StatsError> {
    if groups.len() < 2 {
        return Err(StatsError::TooFewPoints {
            needed: 2,
            got: groups.len(),
        });
    }
    let (mut k_all, mut n_all) = (0u64, 0u64);
    for &(k, n) in groups {
        if n == 0 {
            return Err(StatsError::Empty);
        }
        if k > n {
            return Err(StatsError::SuccessesExceedTrials { successes: k, n });
        }
        k_all = k_all.saturating_add(k);
        n_all = n_all.saturating_add(n);
    }
    let pooled = k_all as f64 / n_all as f64;
    if pooled <= 0.0 || pooled >= 1.0 {
        return Err(StatsError::InvalidParameter {
            name: "pooled",
            value: pooled,
            expected: "a pooled success rate strictly between 0 and 1",
        });
    }
    let statistic: f64 = groups
        .iter()
        .map(|&(k, n)| {
            let (k, n) = (k as f64, n as f64);
            let (e_yes, e_no) = (n * pooled, n * (1.0 - pooled));
            (k - e_yes).powi(2) / e_yes + ((n - k) - e_no).powi(2) / e_no
        })
        .sum();
    let dof = groups.len() as u64 - 1;
    // dof >= 1, so the distribution exists.
    let p = ChiSquared::new(dof as f64).map_or(f64::NAN, |d| d.sf(statistic));
    Ok(Homogeneity {
        statistic,
        dof,
        p,
        pooled,
    })
}

/// A confidence interval on a proportion, as fractions in `[0, 1]`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Interval {
    /// Lower bound.
    pub lo: f64,
    /// Upper bound.
    pub hi: f64,
}

/// The two-sided standard normal critical value for `confidence`, e.g.
/// 1.959963984540054 for 0.95 (scipy `norm.isf((1 - confidence) / 2)`).
///
/// # Errors
/// [`StatsError::InvalidParameter`] unless `0 < confidence < 1`.
pub fn z_critical(confidence: f64) -> Result<f64, StatsError> {
    if !(confidence > 0.0 && confidence < 1.0) {
        return Err(StatsError::InvalidParameter {
            name: "confidence",
            value: confidence,
            expected: "strictly between 0 and 1",
        });
    }
    // Same operations as statsmodels (alpha, then the upper alpha/2 quantile).
    let alpha = 1.0 - confidence;
    Ok(Normal::standard().inverse_cdf(1.0 - alpha / 2.0))
}

/// The Wilson score interval for `successes` out of `n` trials at `confidence` (e.g.
/// 0.95), as statsmodels `proportion_confint(successes, n, alpha=1-confidence,
/// method="wilson")`:
/// `(p + z²/2n ± z sqrt(p(1-p)/n + z²/4n²)) / (1 + z²/n)` with `p = successes/n`.
///
/// The bounds are exactly 0 when `successes == 0` and exactly 1 when `successes == n`
/// (where the formula gives them up to rounding).
///
/// # Errors
/// [`StatsError::Empty`] for `n == 0`, [`StatsError::SuccessesExceedTrials`],
/// [`StatsError::InvalidParameter`] for a confidence outside (0, 1).
pub fn wilson(successes: u64, n: u64, confidence: f64) -> Result<Interval, StatsError> {
    if n == 0 {
        return Err(StatsError::Empty);
    }
    if successes > n {
        return Err(StatsError::SuccessesExceedTrials { successes, n });
    }
    let z = z_critical(confidence)?;
    let nf = n as f64;
    let p = successes as f64 / nf;
    let z2 = z * z;
    let denom = 1.0 + z2 / nf;
    let center = (p + z2 / (2.0 * nf)) / denom;
    let half = z * (p * (1.0 - p) / nf + z2 / (4.0 * nf * nf)).sqrt() / denom;
    let lo = if successes == 0 {
        0.0
    } else {
        (center - half).max(0.0)
    };
    let hi = if successes == n {
        1.0
    } else {
        (center + half).min(1.0)
    };
    Ok(Interval { lo, hi })
}

/// Mean and sample standard deviation of a sample.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MeanSd {
    /// Arithmetic mean.
    pub mean: f64,
    /// Sample standard deviation (divisor `n - 1`); 0 when `n == 1`.
    pub sd: f64,
    /// Sample size.
    pub n: usize,
}

/// Mean and sample standard deviation (numpy `mean(xs)`, `std(xs, ddof=1)`), in two
/// passes for accuracy. A single observation has `sd = 0` (not NaN).
///
/// # Errors
/// [`StatsError::Empty`] for no observations, [`StatsError::NonFinite`] for a NaN or
/// infinite one.
pub fn mean_sd(xs: &[f64]) -> Result<MeanSd, StatsError> {
    check_finite("x", xs)?;
    let n = xs.len();
    if n == 0 {
        return Err(StatsError::Empty);
    }
    let mean = xs.iter().sum::<f64>() / n as f64;
    let sd = if n < 2 {
        0.0
    } else {
        let ss: f64 = xs.iter().map(|x| (x - mean) * (x - mean)).sum();
        (ss / (n - 1) as f64).sqrt()
    };
    Ok(MeanSd { mean, sd, n })
}

/// Two-sided exact McNemar p-value from the discordant counts: `b` pairs where A
/// succeeded and B failed, `c` the reverse. As statsmodels `mcnemar([[_, b], [c, _]],
/// exact=True)`: `p = min(1, 2 * BinomCdf(min(b, c); b + c, 1/2))`; `b + c == 0` gives 1.
pub fn mcnemar_exact(b: u64, c: u64) -> f64 {
    // Saturating: counts near 2^64 are not evaluations, but must not panic either.
    let n = b.saturating_add(c);
    if n == 0 {
        return 1.0;
    }
    let k = b.min(c);
    // p = 1/2 is a valid probability, so `new` cannot fail; 1.0 is never reached.
    let cdf = Binomial::new(0.5, n).map_or(1.0, |d| d.cdf(k));
    (2.0 * cdf).min(1.0)
}

/// Discordant pair counts of two paired success records.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Discordant {
    /// Pairs where the first method succeeded and the second failed.
    pub b: u64,
    /// Pairs where the second method succeeded and the first failed.
    pub c: u64,
}

/// Counts the discordant pairs of `a[i]`, `b[i]` (the same instance under two methods).
/// Two empty slices give `b = c = 0`.
///
/// # Errors
/// [`StatsError::LengthMismatch`] if the slices differ in length.
pub fn discordant_pairs(a: &[bool], b: &[bool]) -> Result<Discordant, StatsError> {
    check_paired(a.len(), b.len())?;
    let mut d = Discordant { b: 0, c: 0 };
    for (&x, &y) in a.iter().zip(b) {
        match (x, y) {
            (true, false) => d.b += 1,
            (false, true) => d.c += 1,
            _ => {}
        }
    }
    Ok(d)
}

/// The exact McNemar test of two paired success records.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct McNemar {
    /// Pairs where the first method succeeded and the second failed.
    pub b: u64,
    /// Pairs where the second method succeeded and the first failed.
    pub c: u64,
    /// Two-sided exact p-value, [`mcnemar_exact`]`(b, c)`.
    pub p_value: f64,
}

/// [`discordant_pairs`] then [`mcnemar_exact`].
///
/// # Errors
/// [`StatsError::LengthMismatch`] if the slices differ in length.
pub fn mcnemar_paired(a: &[bool], b: &[bool]) -> Result<McNemar, StatsError> {
    let d = discordant_pairs(a, b)?;
    Ok(McNemar {
        b: d.b,
        c: d.c,
        p_value: mcnemar_exact(d.b, d.c),
    })
}

/// How [`wilcoxon_signed_rank_with`] computes the p-value.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum WilcoxonMethod {
    /// scipy 1.17's `method="auto"` rule, with `N` the number of pairs *including* zero
    /// differences: `N > 50` → `Normal`; else no zero differences and no ties among the
    /// |differences| → `Exact`; else `N <= 13` → `Permutation` (scipy runs
    /// `permutation_test`, which enumerates all 2^N sign flips, so it is exact and
    /// deterministic there); else `Normal`.
    #[default]
    Auto,
    /// The exact null distribution of W+ over ranks 1..n (scipy `method="exact"`).
    /// Valid with zero differences (they are dropped first), an error with ties.
    Exact,
    /// The exact sign-flip (permutation) distribution of W+ given the observed average
    /// ranks: exact with ties too (scipy `PermutationMethod()` when 2^N <= its 9999
    /// resamples).
    Permutation,
    /// The normal approximation with the tie-corrected variance (scipy
    /// `method="asymptotic"`).
    Normal,
}

/// The p-value path a signed-rank test took.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PValueMethod {
    /// Exact null distribution over distinct ranks.
    Exact,
    /// Exact sign-flip distribution given the tied ranks.
    Permutation,
    /// Normal approximation.
    Normal,
}

/// Options of [`wilcoxon_signed_rank_with`]; the default is scipy's default.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct WilcoxonOptions {
    /// How to compute the p-value.
    pub method: WilcoxonMethod,
    /// Continuity correction of the normal approximation (scipy `correction`, default
    /// false): `z` moves 0.5 / se toward 0.
    pub correction: bool,
}

/// Largest number of non-zero differences for an exact or permutation distribution
/// (its cost grows as n³).
pub const MAX_EXACT_N: usize = 1000;

/// The result of a two-sided Wilcoxon signed-rank test.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Wilcoxon {
    /// `min(W+, W-)`, scipy's two-sided `statistic`.
    pub statistic: f64,
    /// Sum of the ranks of the positive differences `x - y`.
    pub w_plus: f64,
    /// Sum of the ranks of the negative differences.
    pub w_minus: f64,
    /// Two-sided p-value.
    pub p_value: f64,
    /// Non-zero differences used (zeros are dropped: scipy `zero_method="wilcox"`).
    pub n: usize,
    /// Zero differences dropped.
    pub zeros: usize,
    /// The path taken.
    pub method: PValueMethod,
    /// For [`PValueMethod::Normal`]: the z statistic, `-|z|` as scipy's two-sided
    /// `zstatistic`.
    pub z: Option<f64>,
}

/// Two-sided Wilcoxon signed-rank test of paired samples `x`, `y` with scipy's defaults:
/// [`wilcoxon_signed_rank_with`] and [`WilcoxonOptions::default`].
///
/// # Errors
/// As [`wilcoxon_signed_rank_with`].
pub fn wilcoxon_signed_rank(x: &[f64], y: &[f64]) -> Result<Wilcoxon, StatsError> {
    wilcoxon_signed_rank_with(x, y, WilcoxonOptions::default())
}

/// Two-sided Wilcoxon signed-rank test of paired samples `x`, `y`, as
/// `scipy.stats.wilcoxon(x, y, correction=..., method=...)` (scipy 1.17.1):
///
/// - differences `d = x - y`; zeros are dropped (`zero_method="wilcox"`); the rest are
///   ranked by |d| with average ranks for ties;
/// - `statistic = min(W+, W-)`;
/// - exact and permutation: `p = min(1, 2 min(P(W+ <= w), P(W+ >= w)))` under the null;
/// - normal: `z = (W+ - n(n+1)/4) / se`,
///   `se² = (n(n+1)(2n+1) - Σ(t³ - t)/2) / 24` over tie groups of size t,
///   `p = 2 Φ(-|z|)`; no continuity correction unless asked.
///
/// Where scipy answers NaN, this answers: all differences zero gives `statistic = 0`,
/// `p_value = 1`, `n = 0`, method `Exact` (the null distribution of an empty sum is a
/// point mass at 0), `z = None`.
///
/// # Errors
/// [`StatsError::LengthMismatch`], [`StatsError::Empty`] for no pairs,
/// [`StatsError::NonFinite`] for a NaN or infinite observation,
/// [`StatsError::ExactWithTies`] for `Exact` with tied |differences|,
/// [`StatsError::TooLargeForExact`] for `Exact` or `Permutation` over more than
/// [`MAX_EXACT_N`] differences.
pub fn wilcoxon_signed_rank_with(
    x: &[f64],
    y: &[f64],
    options: WilcoxonOptions,
) -> Result<Wilcoxon, StatsError> {
    check_paired(x.len(), y.len())?;
    if x.is_empty() {
        return Err(StatsError::Empty);
    }
    check_finite("x", x)?;
    check_finite("y", y)?;
    let pairs = x.len();

    // (|d|, d > 0) of the non-zero differences, by |d|.
    let mut nz: Vec<(f64, bool)> = x
        .iter()
        .zip(y)
        .map(|(a, b)| a - b)
        .filter(|d| *d != 0.0)
        .map(|d| (d.abs(), d > 0.0))
        .collect();
    nz.sort_by(|a, b| a.0.total_cmp(&b.0));
    let n = nz.len();
    let zeros = pairs - n;

    // Doubled ranks keep average ranks (k or k + 1/2) integral, so the exact and
    // permutation distributions are over integers.
    let mut ranks2 = Vec::with_capacity(n);
    let mut w_plus2: u64 = 0;
    let mut tie_term = 0.0;
    let mut has_ties = false;
    let mut i = 0;
    while i < n {
        let mut j = i + 1;
        while j < n && nz[j].0 == nz[i].0 {
            j += 1;
        }
        // Ranks i+1 ..= j share their average (i + 1 + j) / 2.
        let r2 = (i + 1 + j) as u64;
        let t = (j - i) as f64;
        if j - i > 1 {
            has_ties = true;
            tie_term += t * t * t - t;
        }
        for &(_, positive) in &nz[i..j] {
            ranks2.push(r2);
            if positive {
                w_plus2 += r2;
            }
        }
        i = j;
    }
    let total2 = (n * (n + 1)) as u64;
    let w_minus2 = total2 - w_plus2;
    let w_plus = w_plus2 as f64 / 2.0;
    let w_minus = w_minus2 as f64 / 2.0;
    let statistic = w_plus.min(w_minus);

    let mut result = Wilcoxon {
        statistic,
        w_plus,
        w_minus,
        p_value: 1.0,
        n,
        zeros,
        method: PValueMethod::Exact,
        z: None,
    };
    if n == 0 {
        return Ok(result);
    }

    let method = match options.method {
        WilcoxonMethod::Auto if pairs > 50 => PValueMethod::Normal,
        WilcoxonMethod::Auto if !has_ties && zeros == 0 => PValueMethod::Exact,
        WilcoxonMethod::Auto if pairs <= 13 => PValueMethod::Permutation,
        WilcoxonMethod::Auto => PValueMethod::Normal,
        WilcoxonMethod::Exact if has_ties => return Err(StatsError::ExactWithTies),
        WilcoxonMethod::Exact => PValueMethod::Exact,
        WilcoxonMethod::Permutation => PValueMethod::Permutation,
        WilcoxonMethod::Normal => PValueMethod::Normal,
    };
    result.method = method;
    match method {
        PValueMethod::Exact | PValueMethod::Permutation => {
            if n > MAX_EXACT_N {
                return Err(StatsError::TooLargeForExact {
                    n,
                    max: MAX_EXACT_N,
                });
            }
            result.p_value = sign_flip_p(&ranks2, w_plus2);
        }
        PValueMethod::Normal => {
            let nf = n as f64;
            let mean = nf * (nf + 1.0) / 4.0;
            // Positive: tie groups remove at most n(n²-1)/2 of n(n+1)(2n+1).
            let se = ((nf * (nf + 1.0) * (2.0 * nf + 1.0) - tie_term / 2.0) / 24.0).sqrt();
            let mut z = (w_plus - mean) / se;
            // scipy subtracts sign(z) * 0.5 / se, and sign(0) = 0.
            if options.correction && z != 0.0 {
                z -= z.signum() * 0.5 / se;
            }
            result.p_value = (2.0 * Normal::standard().sf(z.abs())).min(1.0);
            result.z = Some(-z.abs());
        }
    }
    Ok(result)
}

/// Two-sided p of the observed doubled W+ under independent fair sign flips of each
/// (doubled) rank: the exact null distribution, by dynamic programming over sums.
fn sign_flip_p(ranks2: &[u64], w_plus2: u64) -> f64 {
    // Without ties every doubled rank is even: halve them to halve the table.
    let g = if ranks2.iter().all(|r| r % 2 == 0) {
        2
    } else {
        1
    };
    let total: u64 = ranks2.iter().map(|r| r / g).sum();
    let obs = (w_plus2 / g) as usize;
    let mut pmf = vec![0.0f64; total as usize + 1];
    pmf[0] = 1.0;
    let mut reach = 0usize;
    for r in ranks2 {
        let w = (r / g) as usize;
        reach += w;
        // Descending, so pmf[s - w] is still the previous step's value. Halving keeps
        // the probabilities dyadic: exact in f64 up to 53 ranks.
        for s in (0..=reach).rev() {
            let add = if s >= w { pmf[s - w] } else { 0.0 };
            pmf[s] = 0.5 * (pmf[s] + add);
        }
    }
    let lower: f64 = pmf[..=obs].iter().sum();
    let upper: f64 = pmf[obs..].iter().sum();
    (2.0 * lower.min(upper)).min(1.0)
}

/// Options of [`fit_budget_curve_with`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FitOptions<'a> {
    /// Weight of each point's squared residual (e.g. `1/σ²`, as scipy `curve_fit` with
    /// `sigma=σ`); `None` weighs all points 1. Finite and >= 0.
    pub weights: Option<&'a [f64]>,
    /// `Some(v)` fixes `sr_min = v` (the paper's `SR_min ≈ 0`); `None` fits it.
    pub sr_min: Option<f64>,
    /// The bracket `[lo, hi]` searched for `lambda` (per budget unit), `0 < lo < hi`.
    pub lambda_range: (f64, f64),
}

impl Default for FitOptions<'_> {
    fn default() -> Self {
        // For budgets in tokens: 90% of the gain between 2 and 2.3 million tokens.
        FitOptions {
            weights: None,
            sr_min: None,
            lambda_range: (1e-6, 1.0),
        }
    }
}

/// A fitted budget-sweep curve `SR(b) = sr_max (1 - exp(-lambda b)) + sr_min`.
#[derive(Debug, Clone, PartialEq)]
pub struct BudgetFit {
    /// Asymptotic gain over `sr_min`.
    pub sr_max: f64,
    /// Success rate at budget 0 (fixed if [`FitOptions::sr_min`] was given).
    pub sr_min: f64,
    /// Rate per budget unit.
    pub lambda: f64,
    /// Observed minus fitted, per point, in input order (unweighted).
    pub residuals: Vec<f64>,
    /// Weighted sum of squared residuals, the minimised objective.
    pub sse: f64,
    /// `sqrt(sse / Σ weights)`: `sqrt(SSE / n)` for unit weights.
    pub rmse: f64,
    /// The best lambda lies at an end of the searched bracket: the data do not pin it
    /// down there (near-linear or already saturated), widen the bracket or distrust it.
    pub lambda_at_bound: bool,
}

impl BudgetFit {
    /// The fitted success rate at budget `b`.
    pub fn predict(&self, b: f64) -> f64 {
        curve(self.sr_max, self.sr_min, self.lambda, b)
    }

    /// The budget at which the gain `sr_max (1 - exp(-lambda b))` reaches `fraction` of
    /// `sr_max`: `-ln(1 - fraction) / lambda`; `ln(10) / lambda` for 0.9.
    ///
    /// # Errors
    /// [`StatsError::InvalidParameter`] unless `0 < fraction < 1` and `lambda` is
    /// positive and finite.
    pub fn budget_for_fraction(&self, fraction: f64) -> Result<f64, StatsError> {
        if !(fraction > 0.0 && fraction < 1.0) {
            return Err(StatsError::InvalidParameter {
                name: "fraction",
                value: fraction,
                expected: "strictly between 0 and 1",
            });
        }
        if !(self.lambda > 0.0 && self.lambda.is_finite()) {
            return Err(StatsError::InvalidParameter {
                name: "lambda",
                value: self.lambda,
                expected: "positive and finite",
            });
        }
        Ok(-(-fraction).ln_1p() / self.lambda)
    }
}

/// [`fit_budget_curve_with`] with unit weights, `sr_min` free and lambda in
/// `[1e-6, 1]`.
///
/// # Errors
/// As [`fit_budget_curve_with`].
pub fn fit_budget_curve(points: &[(f64, f64)]) -> Result<BudgetFit, StatsError> {
    fit_budget_curve_with(points, &FitOptions::default())
}

/// [`fit_budget_curve_with`] with unit weights and `sr_min` fixed at 0.
///
/// # Errors
/// As [`fit_budget_curve_with`].
pub fn fit_budget_curve_zero_floor(points: &[(f64, f64)]) -> Result<BudgetFit, StatsError> {
    fit_budget_curve_with(
        points,
        &FitOptions {
            sr_min: Some(0.0),
            ..FitOptions::default()
        },
    )
}

/// Points of the lambda grid searched before the golden-section refinement.
const LAMBDA_GRID: usize = 401;

/// Least-squares fit of `SR(b) = sr_max (1 - exp(-lambda b)) + sr_min` to points
/// `(budget, success rate)`.
///
/// Method: for a fixed lambda the model is linear in `(sr_max, sr_min)`, solved in
/// closed form (weighted simple regression on `g = 1 - exp(-lambda b)`; with `sr_min`
/// fixed, a regression through the origin). What is left is the 1-D profile
/// `SSE(lambda)`, searched over a log-spaced grid of 401 points on the
/// bracket, then refined by golden-section search on `ln lambda` between the best grid
/// point's neighbours. Unlike a Gauss-Newton or Levenberg-Marquardt run from a starting
/// guess, this finds the global optimum on the bracket unless the profile has two
/// minima within one grid step (1/400 of the bracket's log width). `sr_max` is not
/// constrained in sign.
///
/// # Errors
/// [`StatsError::NonFinite`] for a NaN or infinite budget, rate, weight or fixed
/// `sr_min`; [`StatsError::InvalidParameter`] for a negative budget or weight, or a bad
/// bracket; [`StatsError::LengthMismatch`] for weights of another length;
/// [`StatsError::TooFewPoints`] for fewer than 3 distinct budgets with positive weight
/// (2 with `sr_min` fixed).
pub fn fit_budget_curve_with(
    points: &[(f64, f64)],
    options: &FitOptions<'_>,
) -> Result<BudgetFit, StatsError> {
    let b: Vec<f64> = points.iter().map(|p| p.0).collect();
    let y: Vec<f64> = points.iter().map(|p| p.1).collect();
    check_finite("budget", &b)?;
    check_finite("sr", &y)?;
    if let Some(i) = b.iter().position(|&v| v < 0.0) {
        return Err(StatsError::InvalidParameter {
            name: "budget",
            value: b[i],
            expected: ">= 0",
        });
    }
    let w: Vec<f64> = match options.weights {
        Some(w) => {
            check_paired(points.len(), w.len())?;
            check_finite("weight", w)?;
            if let Some(i) = w.iter().position(|&v| v < 0.0) {
                return Err(StatsError::InvalidParameter {
                    name: "weight",
                    value: w[i],
                    expected: ">= 0",
                });
            }
            w.to_vec()
        }
        None => vec![1.0; points.len()],
    };
    if let Some(s) = options.sr_min {
        check_finite("sr_min", &[s])?;
    }
    let (lo, hi) = options.lambda_range;
    if !(lo > 0.0 && lo.is_finite()) {
        return Err(StatsError::InvalidParameter {
            name: "lambda_range.0",
            value: lo,
            expected: "positive and finite",
        });
    }
    if !(hi > lo && hi.is_finite()) {
        return Err(StatsError::InvalidParameter {
            name: "lambda_range.1",
            value: hi,
            expected: "finite and above lambda_range.0",
        });
    }
    let mut distinct: Vec<f64> = b
        .iter()
        .zip(&w)
        .filter(|(_, w)| **w > 0.0)
        .map(|(b, _)| *b)
        .collect();
    distinct.sort_by(f64::total_cmp);
    distinct.dedup();
    let needed = if options.sr_min.is_some() { 2 } else { 3 };
    if distinct.len() < needed {
        return Err(StatsError::TooFewPoints {
            needed,
            got: distinct.len(),
        });
    }

    let profile = |t: f64| solve_linear(&b, &y, &w, t.exp(), options.sr_min);
    let (t_lo, t_hi) = (lo.ln(), hi.ln());
    let step = (t_hi - t_lo) / (LAMBDA_GRID - 1) as f64;
    let grid_t = |i: usize| {
        if i + 1 == LAMBDA_GRID {
            t_hi
        } else {
            t_lo + step * i as f64
        }
    };
    let mut best = (t_lo, profile(t_lo));
    let mut best_i = 0;
    for i in 1..LAMBDA_GRID {
        let t = grid_t(i);
        let s = profile(t);
        if s.sse < best.1.sse {
            best = (t, s);
            best_i = i;
        }
    }
    let a = grid_t(best_i.saturating_sub(1));
    let c = grid_t((best_i + 1).min(LAMBDA_GRID - 1));
    let (t, s) = golden_section(a, c, |t| profile(t).sse);
    if s < best.1.sse {
        best = (t, profile(t));
    }

    let (t, lin) = best;
    let lambda = t.exp();
    let residuals: Vec<f64> = b
        .iter()
        .zip(&y)
        .map(|(&bi, &yi)| yi - curve(lin.sr_max, lin.sr_min, lambda, bi))
        .collect();
    let sw: f64 = w.iter().sum();
    // Bracket ends in log units; the search converges to within ~1e-12 of them.
    let edge = 1e-9 * (1.0 + t.abs());
    Ok(BudgetFit {
        sr_max: lin.sr_max,
        sr_min: lin.sr_min,
        lambda,
        residuals,
        sse: lin.sse,
        rmse: (lin.sse / sw).sqrt(),
        lambda_at_bound: t - t_lo < edge || t_hi - t < edge,
    })
}

fn curve(sr_max: f64, sr_min: f64, lambda: f64, b: f64) -> f64 {
    // 1 - exp(-x) as -expm1(-x): no cancellation for small lambda * b.
    sr_max * -(-lambda * b).exp_m1() + sr_min
}

#[derive(Debug, Clone, Copy)]
struct Linear {
    sr_max: f64,
    sr_min: f64,
    sse: f64,
}

/// The best `(sr_max, sr_min)` for a fixed lambda, and its weighted SSE.
fn solve_linear(b: &[f64], y: &[f64], w: &[f64], lambda: f64, fixed_min: Option<f64>) -> Linear {
    let g: Vec<f64> = b.iter().map(|&bi| -(-lambda * bi).exp_m1()).collect();
    let (sr_max, sr_min) = match fixed_min {
        Some(m) => {
            let sgg: f64 = g.iter().zip(w).map(|(g, w)| w * g * g).sum();
            let sgy: f64 = g
                .iter()
                .zip(y)
                .zip(w)
                .map(|((g, y), w)| w * g * (y - m))
                .sum();
            // sgg > 0: some positive weight sits on a positive budget.
            (if sgg > 0.0 { sgy / sgg } else { 0.0 }, m)
        }
        None => {
            let sw: f64 = w.iter().sum();
            let gm = g.iter().zip(w).map(|(g, w)| w * g).sum::<f64>() / sw;
            let ym = y.iter().zip(w).map(|(y, w)| w * y).sum::<f64>() / sw;
            let sgg: f64 = g.iter().zip(w).map(|(g, w)| w * (g - gm) * (g - gm)).sum();
            let sgy: f64 = g
                .iter()
                .zip(y)
                .zip(w)
                .map(|((g, y), w)| w * (g - gm) * (y - ym))
                .sum();
            // A huge lambda saturates every point (g ≈ 1 everywhere): g no longer
            // varies, and the best fit is the constant mean.
            let scale: f64 = g.iter().zip(w).map(|(g, w)| w * g * g).sum();
            if sgg > 1e-13 * scale {
                let sr_max = sgy / sgg;
                (sr_max, ym - sr_max * gm)
            } else {
                (0.0, ym)
            }
        }
    };
    let sse = g
        .iter()
        .zip(y)
        .zip(w)
        .map(|((g, y), w)| {
            let r = y - (sr_max * g + sr_min);
            w * r * r
        })
        .sum();
    Linear {
        sr_max,
        sr_min,
        sse,
    }
}

/// Minimises `f` on `[a, b]` by golden-section search; returns `(argmin, min)`.
fn golden_section(mut a: f64, mut b: f64, f: impl Fn(f64) -> f64) -> (f64, f64) {
    const INV_PHI: f64 = 0.618_033_988_749_894_9;
    let mut x1 = b - INV_PHI * (b - a);
    let mut x2 = a + INV_PHI * (b - a);
    let (mut f1, mut f2) = (f(x1), f(x2));
    for _ in 0..200 {
        if (b - a).abs() <= 1e-13 * (1.0 + a.abs().max(b.abs())) {
            break;
        }
        if f1 <= f2 {
            b = x2;
            x2 = x1;
            f2 = f1;
            x1 = b - INV_PHI * (b - a);
            f1 = f(x1);
        } else {
            a = x1;
            x1 = x2;
            f1 = f2;
            x2 = a + INV_PHI * (b - a);
            f2 = f(x2);
        }
    }
    // The ends too: the minimum may sit on a bracket end.
    [(x1, f1), (x2, f2), (a, f(a)), (b, f(b))]
        .into_iter()
        .fold((x1, f1), |best, p| if p.1 < best.1 { p } else { best })
}

fn check_paired(left: usize, right: usize) -> Result<(), StatsError> {
    if left == right {
        Ok(())
    } else {
        Err(StatsError::LengthMismatch { left, right })
    }
}

fn check_finite(what: &'static str, xs: &[f64]) -> Result<(), StatsError> {
    match xs.iter().position(|x| !x.is_finite()) {
        Some(index) => Err(StatsError::NonFinite {
            what,
            index,
            value: xs[index],
        }),
        None => Ok(()),
    }
}

#[cfg(test)]
mod tests {
    //! Reference values computed once with scipy 1.17.1, statsmodels 0.15.0 and numpy
    //! 2.4.6 (Python 3.11); each comment names the call that produced them.

    use super::*;

    fn close(got: f64, want: f64, rel: f64) {
        let tol = rel * want.abs().max(f64::MIN_POSITIVE);
        assert!(
            (got - want).abs() <= tol,
            "got {got:e}, want {want:e} (rel {rel:e})"
        );
    }

    #[test]
    fn homogeneity_matches_scipy_chi2_contingency() {
        // scipy 1.17.1: chi2_contingency([[k, 100 - k] for k in ks], correction=False)
        let of = |ks: &[u64]| ks.iter().map(|&k| (k, 100)).collect::<Vec<_>>();
        let cases: [(&[u64], f64, u64, f64); 4] = [
            // The paper's main table without IO: ReAct .. PACE-C.
            (
                &[5, 6, 9, 10, 10, 11, 13],
                5.640723270440252,
                6,
                0.4646141456448146,
            ),
            // The whole main table.
            (
                &[0, 2, 5, 6, 9, 10, 10, 11, 13],
                22.367560497056903,
                8,
                0.004278590767057197,
            ),
            // The paper's budget sweep.
            (
                &[0, 2, 6, 8, 5, 10, 8, 8, 14],
                22.087184196643157,
                8,
                0.0047568933778338995,
            ),
            (&[3, 7], 1.6842105263157896, 1, 0.19436591080310542),
        ];
        for (ks, stat, dof, p) in cases {
            let h = homogeneity(&of(ks)).unwrap();
            close(h.statistic, stat, 1e-9);
            assert_eq!(h.dof, dof);
            close(h.p, p, 1e-7);
        }
    }

    #[test]
    fn homogeneity_refuses_what_it_cannot_test() {
        assert!(matches!(
            homogeneity(&[(1, 10)]),
            Err(StatsError::TooFewPoints { .. })
        ));
        assert!(matches!(
            homogeneity(&[(1, 10), (0, 0)]),
            Err(StatsError::Empty)
        ));
        assert!(matches!(
            homogeneity(&[(11, 10), (0, 10)]),
            Err(StatsError::SuccessesExceedTrials { .. })
        ));
        assert!(matches!(
            homogeneity(&[(0, 10), (0, 20)]),
            Err(StatsError::InvalidParameter { name: "pooled", .. })
        ));
    }

    #[test]
    fn z_critical_matches_scipy() {
        // scipy: stats.norm.ppf(0.975) -> 1.959963984540054
        close(z_critical(0.95).unwrap(), 1.959963984540054, 1e-12);
        for bad in [0.0, 1.0, -0.5, 1.5, f64::NAN] {
            assert!(matches!(
                z_critical(bad),
                Err(StatsError::InvalidParameter { .. })
            ));
        }
    }

    #[test]
    fn wilson_95_of_100_matches_statsmodels() {
        // statsmodels: proportion_confint(k, 100, alpha=0.05, method="wilson")
        let want = [
            (0, 0.0, 0.03699349820698569),
            (2, 0.00550196755016235, 0.07001179072854391),
            (5, 0.021543679154367966, 0.11175046923191914),
            (6, 0.027786123963188178, 0.12476815445895921),
            (9, 0.048072540002565146, 0.16226212852716312),
            (10, 0.05522913706067509, 0.17436566150491348),
            (11, 0.06254196357064568, 0.1863129650308032),
            (13, 0.0775716742724051, 0.2098035144007643),
            (100, 0.9630065017930143, 1.0),
        ];
        for (k, lo, hi) in want {
            let ci = wilson(k, 100, 0.95).unwrap();
            close(ci.lo, lo, 1e-12);
            close(ci.hi, hi, 1e-12);
        }
        assert_eq!(wilson(0, 100, 0.95).unwrap().lo, 0.0);
        assert_eq!(wilson(100, 100, 0.95).unwrap().hi, 1.0);
    }

    #[test]
    fn wilson_odd_n_and_other_levels_match_statsmodels() {
        // statsmodels: proportion_confint(k, n, alpha=a, method="wilson")
        let want = [
            (7, 37, 0.05, 0.09479978730312012, 0.34204696929838413),
            (0, 1, 0.05, 0.0, 0.7934506856227627),
            (1, 1, 0.05, 0.2065493143772374, 1.0),
            (3, 17, 0.01, 0.04582970654468144, 0.48875679130677474),
            (50, 100, 0.10, 0.4188477961125295, 0.5811522038874706),
        ];
        for (k, n, alpha, lo, hi) in want {
            let ci = wilson(k, n, 1.0 - alpha).unwrap();
            close(ci.lo, lo, 1e-12);
            close(ci.hi, hi, 1e-12);
        }
    }

    #[test]
    fn wilson_rejects_bad_input() {
        assert_eq!(wilson(0, 0, 0.95), Err(StatsError::Empty));
        assert_eq!(
            wilson(5, 4, 0.95),
            Err(StatsError::SuccessesExceedTrials { successes: 5, n: 4 })
        );
        assert!(matches!(
            wilson(1, 4, 1.0),
            Err(StatsError::InvalidParameter { .. })
        ));
        assert!(matches!(
            wilson(1, 4, f64::NAN),
            Err(StatsError::InvalidParameter { .. })
        ));
    }

    #[test]
    fn mean_sd_matches_numpy() {
        // numpy: np.mean(xs) -> 6.666666666666667, np.std(xs, ddof=1) -> 4.060993310344979
        let s = mean_sd(&[12.5, 3.25, 7.0, 9.75, 1.5, 6.0]).unwrap();
        close(s.mean, 6.666666666666667, 1e-14);
        close(s.sd, 4.060993310344979, 1e-14);
        assert_eq!(s.n, 6);
        assert_eq!(
            mean_sd(&[3.5]).unwrap(),
            MeanSd {
                mean: 3.5,
                sd: 0.0,
                n: 1
            }
        );
        assert_eq!(mean_sd(&[]), Err(StatsError::Empty));
        assert!(matches!(
            mean_sd(&[1.0, f64::NAN]),
            Err(StatsError::NonFinite {
                what: "x",
                index: 1,
                ..
            })
        ));
        assert!(matches!(
            mean_sd(&[f64::INFINITY]),
            Err(StatsError::NonFinite { .. })
        ));
    }

    #[test]
    fn mcnemar_exact_matches_statsmodels() {
        // statsmodels: mcnemar(np.array([[40, b], [c, 30]]), exact=True).pvalue
        let want = [
            (0, 0, 1.0),
            (3, 8, 0.2265625),
            (5, 12, 0.143463134765625),
            (12, 5, 0.143463134765625),
            (1, 0, 1.0),
            (7, 7, 1.0),
            (20, 30, 0.20263875106454066),
            (150, 110, 0.01541558283317145),
            (0, 60, 1.734723475976807e-18),
            (2, 100, 2.072337598015598e-27),
        ];
        for (b, c, p) in want {
            close(mcnemar_exact(b, c), p, 1e-11);
        }
    }

    #[test]
    fn mcnemar_exact_large_counts_match_statsmodels() {
        // statsmodels: mcnemar(np.array([[0, b], [c, 0]]), exact=True).pvalue
        let want = [
            (480, 520, 0.2174482932041415),
            (4900, 5100, 0.04658552770494645),
            (49000, 51000, 2.5887160383468943e-10),
            (499000, 501000, 0.0456082998653896),
        ];
        for (b, c, p) in want {
            // statrs' incomplete beta loses a little with the counts: 4e-10 at a million.
            close(mcnemar_exact(b, c), p, 1e-8);
        }
    }

    #[test]
    fn mcnemar_paired_counts_discordant_pairs() {
        let a = [true, true, false, false, true, false, true];
        let b = [true, false, true, false, false, false, false];
        assert_eq!(discordant_pairs(&a, &b).unwrap(), Discordant { b: 3, c: 1 });
        let m = mcnemar_paired(&a, &b).unwrap();
        assert_eq!((m.b, m.c), (3, 1));
        // 2 * P(Bin(4, 1/2) <= 1) = 2 * 5/16
        close(m.p_value, 0.625, 1e-12);
        assert_eq!(
            discordant_pairs(&[], &[]).unwrap(),
            Discordant { b: 0, c: 0 }
        );
        assert_eq!(
            mcnemar_paired(&a, &b[..3]),
            Err(StatsError::LengthMismatch { left: 7, right: 3 })
        );
    }

    // 12 pairs, distinct non-zero |x - y| (numpy default_rng(7), rounded to 0.01).
    const EX_X: [f64; 12] = [
        11.25, 13.97, 12.76, 7.25, 8.0, 13.74, 5.05, 13.21, 12.97, 9.68, 8.03, 7.78,
    ];
    const EX_Y: [f64; 12] = [
        10.61, 11.77, 11.92, 7.49, 5.18, 12.25, 1.4, 10.48, 9.41, 8.53, 5.33, 7.39,
    ];

    #[test]
    fn wilcoxon_small_no_ties_is_exact_like_scipy() {
        // scipy 1.17.1: stats.wilcoxon(EX_X, EX_Y) -> statistic=1.0, pvalue=0.0009765625
        let w = wilcoxon_signed_rank(&EX_X, &EX_Y).unwrap();
        assert_eq!(w.method, PValueMethod::Exact);
        assert_eq!((w.n, w.zeros), (12, 0));
        assert_eq!(w.statistic, 1.0);
        assert_eq!((w.w_plus, w.w_minus), (77.0, 1.0));
        close(w.p_value, 0.0009765625, 1e-12);
        assert_eq!(w.z, None);
        // Swapping the samples swaps W+ and W-, nothing else.
        let r = wilcoxon_signed_rank(&EX_Y, &EX_X).unwrap();
        assert_eq!(
            (r.statistic, r.p_value, r.w_plus),
            (w.statistic, w.p_value, w.w_minus)
        );
    }

    #[test]
    fn wilcoxon_forced_normal_matches_scipy_asymptotic() {
        // scipy 1.17.1: stats.wilcoxon(EX_X, EX_Y, method="asymptotic")
        //   -> statistic=1.0, pvalue=0.0028734139278525227, zstatistic=-2.9809652541003975
        let opts = WilcoxonOptions {
            method: WilcoxonMethod::Normal,
            correction: false,
        };
        let w = wilcoxon_signed_rank_with(&EX_X, &EX_Y, opts).unwrap();
        assert_eq!(w.method, PValueMethod::Normal);
        close(w.p_value, 0.0028734139278525227, 1e-9);
        close(w.z.unwrap(), -2.9809652541003975, 1e-12);
        // scipy 1.17.1: stats.wilcoxon(EX_X, EX_Y, method="asymptotic", correction=True)
        //   -> pvalue=0.0032637169016702288, zstatistic=-2.9417420270727606
        let opts = WilcoxonOptions {
            method: WilcoxonMethod::Normal,
            correction: true,
        };
        let w = wilcoxon_signed_rank_with(&EX_X, &EX_Y, opts).unwrap();
        close(w.p_value, 0.0032637169016702288, 1e-9);
        close(w.z.unwrap(), -2.9417420270727606, 1e-12);
    }

    // 30 integer pairs: tied |differences| and 2 zero differences (numpy default_rng(7)).
    const TZ_X: [f64; 30] = [
        14.0, 10.0, 11.0, 15.0, 19.0, 14.0, 18.0, 19.0, 18.0, 16.0, 14.0, 15.0, 12.0, 14.0, 13.0,
        12.0, 19.0, 10.0, 10.0, 11.0, 19.0, 16.0, 18.0, 12.0, 17.0, 13.0, 14.0, 10.0, 16.0, 18.0,
    ];
    const TZ_Y: [f64; 30] = [
        16.0, 8.0, 12.0, 14.0, 23.0, 18.0, 16.0, 20.0, 22.0, 19.0, 16.0, 17.0, 9.0, 16.0, 13.0,
        9.0, 17.0, 11.0, 12.0, 12.0, 20.0, 19.0, 20.0, 11.0, 19.0, 14.0, 11.0, 7.0, 18.0, 18.0,
    ];

    #[test]
    fn wilcoxon_ties_and_zeros_take_the_normal_path_like_scipy() {
        // scipy 1.17.1: stats.wilcoxon(TZ_X, TZ_Y) -> statistic=141.0,
        //   pvalue=0.15335260559278668 (method="asymptotic" adds
        //   zstatistic=-1.4277889802852743)
        let w = wilcoxon_signed_rank(&TZ_X, &TZ_Y).unwrap();
        assert_eq!(w.method, PValueMethod::Normal);
        assert_eq!((w.n, w.zeros), (28, 2));
        assert_eq!(w.statistic, 141.0);
        close(w.p_value, 0.15335260559278668, 1e-9);
        close(w.z.unwrap(), -1.4277889802852743, 1e-12);
        // scipy 1.17.1: stats.wilcoxon(TZ_X, TZ_Y, correction=True)
        //   -> statistic=141.0, pvalue=0.1566951352904453
        let opts = WilcoxonOptions {
            correction: true,
            ..WilcoxonOptions::default()
        };
        let w = wilcoxon_signed_rank_with(&TZ_X, &TZ_Y, opts).unwrap();
        close(w.p_value, 0.1566951352904453, 1e-9);
        // Ties rule the exact distribution out.
        let opts = WilcoxonOptions {
            method: WilcoxonMethod::Exact,
            correction: false,
        };
        assert_eq!(
            wilcoxon_signed_rank_with(&TZ_X, &TZ_Y, opts),
            Err(StatsError::ExactWithTies)
        );
    }

    #[test]
    fn wilcoxon_small_with_ties_is_a_permutation_test_like_scipy() {
        // 10 pairs, 3 zero differences, tied |differences| (numpy default_rng(7)).
        let x = [5.0, 3.0, 2.0, 2.0, 4.0, 7.0, 4.0, 4.0, 5.0, 8.0];
        let y = [5.0, 4.0, 2.0, 3.0, 4.0, 8.0, 5.0, 6.0, 8.0, 6.0];
        // scipy 1.17.1: stats.wilcoxon(x, y) -> statistic=5.5, pvalue=0.203125
        // (auto: ties and N <= 13 -> permutation_test over all 2^10 sign flips)
        let w = wilcoxon_signed_rank(&x, &y).unwrap();
        assert_eq!(w.method, PValueMethod::Permutation);
        assert_eq!((w.n, w.zeros), (7, 3));
        assert_eq!(w.statistic, 5.5);
        close(w.p_value, 0.203125, 1e-12);
    }

    #[test]
    fn wilcoxon_100_pairs_take_the_normal_path_like_scipy() {
        // 100 pipeline times (s) to 0.1 s, one zero difference and many ties
        // (numpy default_rng(7): a = gamma(4, 2.5), b = a * uniform(0.6, 1.1), rounded).
        let x = [
            4.6, 8.3, 15.8, 5.9, 2.6, 8.7, 12.9, 7.5, 18.6, 7.8, 8.6, 4.8, 7.2, 12.7, 12.8, 15.2,
            12.3, 10.9, 2.5, 5.5, 24.7, 6.5, 11.7, 8.2, 11.9, 8.8, 5.0, 5.6, 10.1, 6.6, 2.5, 11.0,
            13.8, 13.3, 13.4, 3.6, 17.9, 7.9, 5.2, 6.8, 5.9, 4.3, 8.4, 9.2, 7.7, 9.2, 7.8, 5.8,
            6.3, 10.9, 3.8, 6.5, 13.2, 9.5, 11.5, 8.5, 4.5, 6.9, 9.0, 6.9, 7.8, 9.3, 12.8, 6.7,
            14.5, 8.5, 13.4, 14.3, 18.5, 13.9, 14.0, 18.3, 3.2, 5.1, 13.8, 2.3, 9.4, 9.4, 3.7, 5.3,
            11.8, 11.3, 6.4, 5.5, 5.9, 10.9, 4.0, 8.7, 3.8, 13.2, 9.6, 15.9, 2.2, 2.6, 6.3, 17.1,
            4.6, 15.7, 9.4, 9.4,
        ];
        let y = [
            4.8, 6.1, 11.9, 6.0, 2.4, 6.0, 10.5, 7.8, 14.7, 7.5, 5.6, 4.6, 7.1, 12.9, 12.0, 11.9,
            7.8, 9.4, 2.4, 3.8, 18.1, 5.6, 11.4, 8.6, 7.9, 6.1, 5.0, 5.2, 9.7, 7.2, 2.7, 11.2,
            13.6, 10.6, 12.3, 2.5, 17.5, 7.7, 5.0, 5.6, 4.7, 3.5, 5.2, 9.4, 6.7, 7.3, 6.8, 5.6,
            5.0, 11.1, 4.0, 5.2, 8.8, 9.3, 12.6, 5.7, 4.3, 7.0, 9.5, 4.6, 5.0, 10.2, 8.4, 4.6,
            12.9, 7.0, 13.1, 9.9, 19.6, 9.8, 13.8, 11.6, 2.7, 3.1, 10.4, 1.7, 9.0, 7.8, 2.3, 5.8,
            12.3, 12.0, 4.6, 4.4, 4.2, 7.2, 2.5, 7.4, 2.5, 9.1, 9.9, 13.4, 1.5, 2.4, 4.6, 14.8,
            3.4, 13.5, 8.6, 8.2,
        ];
        // scipy 1.17.1: stats.wilcoxon(x, y) -> statistic=493.0, pvalue=4.5512100983446125e-12
        // (method="asymptotic" adds zstatistic=-6.918913384176963)
        let w = wilcoxon_signed_rank(&x, &y).unwrap();
        assert_eq!(w.method, PValueMethod::Normal);
        assert_eq!((w.n, w.zeros), (99, 1));
        assert_eq!(w.statistic, 493.0);
        close(w.p_value, 4.5512100983446125e-12, 1e-8);
        close(w.z.unwrap(), -6.918913384176963, 1e-12);
    }

    #[test]
    fn wilcoxon_60_pairs_auto_normal_and_forced_exact_match_scipy() {
        // 60 pairs with distinct |differences| (numpy default_rng(11), uniform(0, 10) to
        // 0.001).
        let x = [
            1.286, 4.993, 6.015, 0.287, 1.479, 9.282, 0.704, 1.298, 9.483, 6.219, 3.69, 5.114,
            6.628, 2.753, 1.38, 7.88, 6.704, 5.124, 8.167, 5.491, 9.809, 2.045, 5.537, 4.836,
            3.533, 5.916, 2.353, 8.022, 8.673, 1.288, 4.671, 2.771, 0.831, 8.959, 4.299, 1.477,
            6.734, 2.022, 9.014, 2.171, 0.331, 2.008, 3.457, 4.689, 9.061, 6.974, 3.393, 0.169,
            1.598, 9.964, 4.597, 6.91, 0.547, 0.341, 8.459, 5.879, 3.087, 3.174, 0.892, 1.727,
        ];
        let y = [
            0.246, 8.391, 4.663, 1.272, 7.392, 1.957, 0.619, 5.984, 8.958, 0.269, 8.051, 1.902,
            0.929, 0.18, 2.93, 7.271, 4.932, 8.529, 2.172, 3.152, 2.581, 9.783, 9.41, 3.407, 4.36,
            3.143, 7.465, 0.4, 0.674, 4.04, 2.451, 8.452, 7.418, 5.458, 6.615, 6.923, 7.811, 9.275,
            1.497, 6.261, 1.436, 4.431, 7.863, 8.947, 7.592, 0.354, 3.594, 1.631, 9.988, 1.44,
            2.443, 3.572, 0.609, 8.704, 6.364, 1.597, 4.983, 0.787, 6.11, 2.317,
        ];
        // scipy 1.17.1: stats.wilcoxon(x, y) -> statistic=888.0, pvalue=0.8424479203275195
        // (method="asymptotic" adds zstatistic=-0.19876328104391575)
        let w = wilcoxon_signed_rank(&x, &y).unwrap();
        assert_eq!(w.method, PValueMethod::Normal);
        assert_eq!(w.statistic, 888.0);
        close(w.p_value, 0.8424479203275195, 1e-9);
        close(w.z.unwrap(), -0.19876328104391575, 1e-12);
        // scipy 1.17.1: stats.wilcoxon(x, y, method="exact")
        //   -> statistic=888.0, pvalue=0.8464543779687735
        for method in [WilcoxonMethod::Exact, WilcoxonMethod::Permutation] {
            let opts = WilcoxonOptions {
                method,
                correction: false,
            };
            let w = wilcoxon_signed_rank_with(&x, &y, opts).unwrap();
            close(w.p_value, 0.8464543779687735, 1e-9);
        }
    }

    #[test]
    fn wilcoxon_degenerate_and_bad_input() {
        // scipy 1.17.1: stats.wilcoxon([1, 2, 3], [1, 2, 3]) -> statistic=0.0, pvalue=1.0;
        // with 20 equal pairs scipy gives pvalue=nan: here p = 1 whatever N.
        for n in [3, 20, 80] {
            let x: Vec<f64> = (0..n).map(f64::from).collect();
            let w = wilcoxon_signed_rank(&x, &x).unwrap();
            assert_eq!(
                (w.statistic, w.p_value, w.n, w.zeros),
                (0.0, 1.0, 0, n as usize)
            );
            assert_eq!((w.method, w.z), (PValueMethod::Exact, None));
        }
        assert_eq!(
            wilcoxon_signed_rank(&[1.0, 2.0], &[1.0]),
            Err(StatsError::LengthMismatch { left: 2, right: 1 })
        );
        assert_eq!(wilcoxon_signed_rank(&[], &[]), Err(StatsError::Empty));
        assert!(matches!(
            wilcoxon_signed_rank(&[1.0, 2.0], &[0.5, f64::NAN]),
            Err(StatsError::NonFinite {
                what: "y",
                index: 1,
                ..
            })
        ));
        let big: Vec<f64> = (1..=1001).map(f64::from).collect();
        let zero = vec![0.0; 1001];
        let opts = WilcoxonOptions {
            method: WilcoxonMethod::Exact,
            correction: false,
        };
        assert_eq!(
            wilcoxon_signed_rank_with(&big, &zero, opts),
            Err(StatsError::TooLargeForExact {
                n: 1001,
                max: MAX_EXACT_N
            })
        );
    }

    /// The paper's budget sweep: (thinking budget in tokens, success rate).
    const SWEEP: [(f64, f64); 9] = [
        (30.0, 0.00),
        (100.0, 0.02),
        (200.0, 0.06),
        (300.0, 0.08),
        (450.0, 0.05),
        (600.0, 0.10),
        (900.0, 0.08),
        (1200.0, 0.08),
        (2400.0, 0.14),
    ];

    fn sse_of(fit: &BudgetFit) -> f64 {
        SWEEP
            .iter()
            .map(|&(b, y)| (y - fit.predict(b)).powi(2))
            .sum()
    }

    #[test]
    fn budget_fit_beats_or_matches_curve_fit() {
        let fit = fit_budget_curve(&SWEEP).unwrap();
        // scipy 1.17.1: optimize.curve_fit(lambda b, smax, lam, smin:
        //   smax*(1-np.exp(-lam*b))+smin, b, sr, p0=[0.15, 0.001, 0.0])
        //   -> smax=0.11291579377340472, lam=0.0015541927249642237,
        //      smin=0.011155689070911799, SSE=0.0034395386144823355
        assert!(fit.sse <= 0.0034395386144823355, "sse {}", fit.sse);
        close(fit.sr_max, 0.11291579377340472, 1e-3);
        close(fit.lambda, 0.0015541927249642237, 1e-3);
        close(fit.sr_min, 0.011155689070911799, 1e-2);
        // The global optimum: the same profile (closed-form linear part) on a 200001-point
        // log grid of lambda in [1e-6, 1], refined by scipy.optimize.minimize_scalar
        // (tol=1e-12) -> lam=0.0015548033570501293, smax=0.11290994410879815,
        // smin=0.011148095916634019, SSE=0.0034395385625591523.
        close(fit.lambda, 0.0015548033570501293, 1e-6);
        close(fit.sr_max, 0.11290994410879815, 1e-6);
        close(fit.sr_min, 0.011148095916634019, 1e-6);
        close(fit.sse, 0.0034395385625591523, 1e-9);
        close(
            fit.budget_for_fraction(0.9).unwrap(),
            1480.949396303501,
            1e-6,
        );
        close(
            fit.budget_for_fraction(0.9).unwrap(),
            10f64.ln() / fit.lambda,
            1e-14,
        );
        assert!(!fit.lambda_at_bound);
        // Residuals are observed minus fitted; RMSE is sqrt(SSE / n).
        assert_eq!(fit.residuals.len(), SWEEP.len());
        for (r, &(b, y)) in fit.residuals.iter().zip(&SWEEP) {
            close(*r, y - fit.predict(b), 1e-12);
        }
        close(fit.sse, sse_of(&fit), 1e-12);
        close(fit.rmse, (fit.sse / 9.0).sqrt(), 1e-14);
    }

    #[test]
    fn budget_fit_zero_floor_matches_curve_fit() {
        let fit = fit_budget_curve_zero_floor(&SWEEP).unwrap();
        assert_eq!(fit.sr_min, 0.0);
        // scipy 1.17.1: optimize.curve_fit(lambda b, smax, lam: smax*(1-np.exp(-lam*b)),
        //   b, sr, p0=[0.15, 0.001]) -> smax=0.11237085998211814,
        //   lam=0.0023592221387729612, SSE=0.0034964262402649685
        assert!(fit.sse <= 0.0034964262402649685, "sse {}", fit.sse);
        close(fit.sr_max, 0.11237085998211814, 1e-3);
        close(fit.lambda, 0.0023592221387729612, 1e-3);
        // Global optimum as above (profile grid + minimize_scalar): lam=0.00235948675700766,
        // smax=0.11236707578244375, SSE=0.0034964262235104866, ln(10)/lam=975.8838807445659.
        close(fit.lambda, 0.00235948675700766, 1e-6);
        close(fit.sr_max, 0.11236707578244375, 1e-6);
        close(fit.sse, 0.0034964262235104866, 1e-9);
        close(
            fit.budget_for_fraction(0.9).unwrap(),
            975.8838807445659,
            1e-6,
        );
    }

    #[test]
    fn budget_fit_weighted_beats_curve_fit() {
        let w = [1.0, 2.0, 3.0, 1.0, 2.0, 3.0, 1.0, 2.0, 3.0];
        let opts = FitOptions {
            weights: Some(&w),
            ..FitOptions::default()
        };
        let fit = fit_budget_curve_with(&SWEEP, &opts).unwrap();
        // scipy 1.17.1: optimize.curve_fit(f, b, sr, p0=[0.1, 0.003, 0.0],
        //   sigma=1/np.sqrt(w)) -> smax=0.11891046386993616, lam=0.0011544864076699296,
        //   smin=0.019859284913572285, weighted SSE=0.006400927975834685
        assert!(fit.sse <= 0.006400927975834685, "sse {}", fit.sse);
        close(fit.sr_max, 0.11891046386993616, 1e-3);
        close(fit.lambda, 0.0011544864076699296, 1e-3);
        let wsse: f64 = fit.residuals.iter().zip(&w).map(|(r, w)| w * r * r).sum();
        close(fit.sse, wsse, 1e-12);
        close(fit.rmse, (wsse / w.iter().sum::<f64>()).sqrt(), 1e-14);
    }

    #[test]
    fn budget_fit_recovers_an_exact_curve() {
        let pts: Vec<(f64, f64)> = [10.0, 50.0, 100.0, 300.0, 700.0, 1500.0, 4000.0]
            .iter()
            .map(|&b| (b, 0.4 * -(-0.003f64 * b).exp_m1() + 0.05))
            .collect();
        let fit = fit_budget_curve(&pts).unwrap();
        close(fit.lambda, 0.003, 1e-7);
        close(fit.sr_max, 0.4, 1e-7);
        close(fit.sr_min, 0.05, 1e-6);
        assert!(fit.sse < 1e-20);
    }

    #[test]
    fn budget_fit_flags_a_lambda_on_the_bracket() {
        // A straight line: the best lambda is the smallest allowed.
        let pts = [(100.0, 0.1), (200.0, 0.2), (300.0, 0.3), (400.0, 0.4)];
        let fit = fit_budget_curve(&pts).unwrap();
        assert!(fit.lambda_at_bound);
        close(fit.lambda, 1e-6, 1e-9);
    }

    #[test]
    fn budget_fit_rejects_bad_input() {
        assert_eq!(
            fit_budget_curve(&SWEEP[..2]),
            Err(StatsError::TooFewPoints { needed: 3, got: 2 })
        );
        assert_eq!(
            fit_budget_curve(&[(10.0, 0.1), (10.0, 0.2), (20.0, 0.3)]),
            Err(StatsError::TooFewPoints { needed: 3, got: 2 })
        );
        assert!(fit_budget_curve_zero_floor(&SWEEP[..2]).is_ok());
        assert!(matches!(
            fit_budget_curve(&[(10.0, 0.1), (f64::NAN, 0.2), (20.0, 0.3)]),
            Err(StatsError::NonFinite {
                what: "budget",
                index: 1,
                ..
            })
        ));
        assert!(matches!(
            fit_budget_curve(&[(10.0, 0.1), (20.0, f64::INFINITY), (30.0, 0.3)]),
            Err(StatsError::NonFinite {
                what: "sr",
                index: 1,
                ..
            })
        ));
        assert!(matches!(
            fit_budget_curve(&[(-10.0, 0.1), (20.0, 0.2), (30.0, 0.3)]),
            Err(StatsError::InvalidParameter { name: "budget", .. })
        ));
        let w = [1.0, -1.0];
        let opts = FitOptions {
            weights: Some(&w),
            ..FitOptions::default()
        };
        assert!(matches!(
            fit_budget_curve_with(&SWEEP[..2], &opts),
            Err(StatsError::InvalidParameter { name: "weight", .. })
        ));
        let opts = FitOptions {
            weights: Some(&w[..1]),
            ..FitOptions::default()
        };
        assert_eq!(
            fit_budget_curve_with(&SWEEP, &opts),
            Err(StatsError::LengthMismatch { left: 9, right: 1 })
        );
        // Zero weight removes a point from the count of distinct budgets.
        let w = [1.0, 1.0, 0.0];
        let opts = FitOptions {
            weights: Some(&w),
            ..FitOptions::default()
        };
        assert_eq!(
            fit_budget_curve_with(&SWEEP[..3], &opts),
            Err(StatsError::TooFewPoints { needed: 3, got: 2 })
        );
        for range in [
            (0.0, 1.0),
            (1.0, 0.5),
            (1e-6, f64::INFINITY),
            (f64::NAN, 1.0),
        ] {
            let opts = FitOptions {
                lambda_range: range,
                ..FitOptions::default()
            };
            assert!(matches!(
                fit_budget_curve_with(&SWEEP, &opts),
                Err(StatsError::InvalidParameter { .. })
            ));
        }
        let fit = fit_budget_curve(&SWEEP).unwrap();
        for f in [0.0, 1.0, f64::NAN] {
            assert!(matches!(
                fit.budget_for_fraction(f),
                Err(StatsError::InvalidParameter {
                    name: "fraction",
                    ..
                })
            ));
        }
        let flat = BudgetFit { lambda: 0.0, ..fit };
        assert!(matches!(
            flat.budget_for_fraction(0.9),
            Err(StatsError::InvalidParameter { name: "lambda", .. })
        ));
    }
}
