//! The PBASC sampling policy section (`[sampling]`, and each entry of `[loops] sampling`):
//! Γ_d (11)-(16) or FSP, its semantic checks and the policy it builds.

use nalgebra::DVector;

use crate::control::trigger::{
    Comparison, Fsp, GammaD, GammaDParams, RhoSpec, SamplingPolicy, decay_rate,
};
use crate::scenario::limits::{MAX_GAMMA_D_STEPS, check_timer_duration, soft};
use crate::scenario::{MatrixSpec, ScenarioError, Source, require};
use crate::time::SimDuration;

/// `[sampling]` (and `[loops] sampling` entries): `policy = "gamma_d"` or `"fsp"`.
#[derive(Debug, Clone, PartialEq, serde::Deserialize, serde::Serialize, schemars::JsonSchema)]
#[serde(tag = "policy", rename_all = "snake_case", deny_unknown_fields)]
#[schemars(rename = "PbascSamplingSection")]
pub enum SamplingSection {
    /// The self-triggered policy Γ_d (11)-(16).
    GammaD {
        /// T_min (15).
        t_min: SimDuration,
        /// T_max (16).
        t_max: SimDuration,
        /// Δ (14).
        delta: SimDuration,
        /// P of the storage function V(e) = eᵀPe (11): positive definite.
        p: MatrixSpec,
        /// ρ of (12)-(13): `{ fraction_of_rho0 = 0.5 }` (default) or `{ absolute_per_s = 5.0 }`.
        #[serde(default)]
        rho: RhoSpec,
        /// How h_d <= 0 is decided: `{ kind = "dead_band", abs, rel }` (default) or
        /// `{ kind = "literal" }`.
        #[serde(default)]
        comparison: Comparison,
    },
    /// A fixed sampling period (the paper's baseline uses T_min = 10 ms).
    Fsp {
        /// The period.
        period: SimDuration,
    },
}

/// The semantic checks of one sampling section (T_min <= T_max, Δ on the grid, P positive
/// definite, 0 < ρ < ρ_0, ...), with errors located at `key.<field>` (`key` is `sampling` or
/// `loops.sampling.<i>`), for `n` joints and Λ = diag(`lambda`).
pub fn check(
    src: &Source<'_>,
    key: &str,
    section: &SamplingSection,
    n: usize,
    lambda: &DVector<f64>,
) -> Result<(), ScenarioError> {
    match section {
        SamplingSection::GammaD {
            t_min,
            t_max,
            delta,
            p,
            rho,
            ..
        } => {
            require(
                src,
                !delta.is_zero(),
                &format!("{key}.delta"),
                "Δ must be a positive duration",
            )?;
            require(
                src,
                !t_min.is_zero(),
                &format!("{key}.t_min"),
                "T_min must be a positive duration",
            )?;
            require(
                src,
                t_min <= t_max,
                &format!("{key}.t_min"),
                format!("T_min = {t_min} must not exceed T_max = {t_max}"),
            )?;
            require(
                src,
                delta <= t_min,
                &format!("{key}.delta"),
                format!("Δ = {delta} must not exceed T_min = {t_min}"),
            )?;
            // Each bound is reported at its own key, with both values, so the reader sees
            // which one is off the Δ grid.
            require(
                src,
                t_min.as_nanos() % delta.as_nanos() == 0,
                &format!("{key}.t_min"),
                format!(
                    "T_min = {t_min} must be a whole multiple of Δ = {delta} (every T_i lies on the Δ grid)"
                ),
            )?;
            require(
                src,
                t_max.as_nanos() % delta.as_nanos() == 0,
                &format!("{key}.t_max"),
                format!(
                    "T_max = {t_max} must be a whole multiple of Δ = {delta} (every T_i lies on the Δ grid)"
                ),
            )?;
            let pm = p
                .to_matrix(n)
                .map_err(|m| src.error_key(&format!("{key}.p"), m.to_string()))?;
            require(
                src,
                p.is_positive_definite(n),
                &format!("{key}.p"),
                "P must be symmetric positive definite (11)",
            )?;
            let rho_0 = decay_rate(&pm, lambda)
                .map_err(|e| src.error_key(&format!("{key}.p"), e.to_string()))?;
            // A P that is not diagonal with a Λ that is not scalar can make ΛP + PΛ indefinite:
            // then V = eᵀPe does not decay along e' = -Λe and no ρ satisfies (13). A Λ near the
            // smallest positive double (1e-320 1/s) makes ρ_0 round to 0.
            require(
                src,
                rho_0 > 0.0,
                &format!("{key}.p"),
                format!(
                    "ρ_0 = {} 1/s is not positive, so no ρ satisfies 0 < ρ < ρ_0 (13): \
                     V(e) = eᵀPe does not decrease along e' = -Λe for this P and Λ \
                     (ΛP + PΛ is not positive definite, or Λ is so small that ρ_0 rounds to 0)",
                    six_digits(rho_0)
                ),
            )?;
            match rho {
                RhoSpec::AbsolutePerS(r) => require(
                    src,
                    *r > 0.0 && *r < rho_0,
                    &format!("{key}.rho"),
                    format!(
                        "ρ = {r} 1/s must satisfy 0 < ρ < ρ_0 = {} 1/s (13)",
                        six_digits(rho_0)
                    ),
                )?,
                RhoSpec::FractionOfRho0(f) => {
                    require(
                        src,
                        *f > 0.0 && *f < 1.0,
                        &format!("{key}.rho"),
                        format!(
                            "fraction_of_rho0 = {f} must be in (0, 1), so that 0 < ρ < ρ_0 (13)"
                        ),
                    )?;
                    // ρ = f ρ_0 in floating point, as the policy computes it: a subnormal ρ_0
                    // (a λ of 1e-310 1/s) can round ρ to 0 or to ρ_0, which (13) refuses when
                    // the run builds the policy.
                    let r = f * rho_0;
                    require(
                        src,
                        r > 0.0 && r < rho_0,
                        &format!("{key}.rho"),
                        format!(
                            "ρ = fraction_of_rho0 x ρ_0 = {f} x {rho_0:e} 1/s = {r} 1/s does not \
                             satisfy 0 < ρ < ρ_0 (13) in floating point: ρ_0 (from Λ and P) is \
                             too small; raise the gains λ"
                        ),
                    )?
                }
            }
        }
        SamplingSection::Fsp { period } => require(
            src,
            !period.is_zero(),
            &format!("{key}.period"),
            "must be a positive duration",
        )?,
    }
    Ok(())
}

/// `x` rounded to six significant digits, for messages: ρ_0 is an eigenvalue computed in
/// floating point, so an exact 20 comes out as 19.999999999999996, which reads as a bug.
pub fn six_digits(x: f64) -> f64 {
    format!("{x:.5e}").parse().unwrap_or(x)
}

/// The range and work limits of one sampling section (`docs/limits.md`): every duration at
/// most [`MAX_DURATION`](crate::scenario::limits::MAX_DURATION) (hard: the plant node adds `T_i` to the clock), and Γ_d's
/// `N_max = T_max / Δ` predictions per decision at most [`MAX_GAMMA_D_STEPS`] (soft). Run after
/// [`check`] (Δ > 0).
pub fn check_limits(
    src: &Source<'_>,
    key: &str,
    section: &SamplingSection,
    allow_large: bool,
) -> Result<(), ScenarioError> {
    match section {
        SamplingSection::GammaD {
            t_min,
            t_max,
            delta,
            ..
        } => {
            for (k, d) in [("t_min", t_min), ("t_max", t_max), ("delta", delta)] {
                check_timer_duration(src, &format!("{key}.{k}"), *d)?;
            }
            let n_max = u128::from(t_max.as_nanos() / delta.as_nanos().max(1));
            soft(
                src,
                allow_large,
                n_max <= MAX_GAMMA_D_STEPS,
                &format!("{key}.t_max"),
                format!(
                    "Γ_d would evaluate up to N_max = T_max / Δ = {t_max} / {delta} = {n_max} \
                     predictions per sample, above the limit of {MAX_GAMMA_D_STEPS}"
                ),
            )
        }
        SamplingSection::Fsp { period } => {
            check_timer_duration(src, &format!("{key}.period"), *period)
        }
    }
}

/// The shortest interval between two samples of a section (T_min, or the FSP period), and the
/// key it is written at (`key.t_min`, `key.period`).
pub fn min_interval(key: &str, section: &SamplingSection) -> (String, SimDuration) {
    match section {
        SamplingSection::GammaD { t_min, .. } => (format!("{key}.t_min"), *t_min),
        SamplingSection::Fsp { period } => (format!("{key}.period"), *period),
    }
}

/// A sampling policy as `summary.json` describes it (`sampling`, and each loop's), keyed by
/// `policy`.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
#[serde(tag = "policy", rename_all = "snake_case")]
pub enum PolicyFigures {
    /// Γ_d (the paper's (15)-(16)) with its bounds and the decay rates it uses.
    GammaD {
        /// ρ_0 of the section's P and Λ.
        rho_0_per_s: f64,
        /// The ρ in use.
        rho_per_s: f64,
        /// T_min.
        t_min_s: f64,
        /// T_max.
        t_max_s: f64,
        /// The section's `delta`.
        delta_s: f64,
    },
    /// The fixed sampling period.
    Fsp {
        /// The period.
        period_s: f64,
    },
}

impl PolicyFigures {
    /// The `policy` key: `"gamma_d"` or `"fsp"`.
    pub fn name(&self) -> &'static str {
        match self {
            PolicyFigures::GammaD { .. } => "gamma_d",
            PolicyFigures::Fsp { .. } => "fsp",
        }
    }
}

/// The policy a section describes, and its `summary.json` description.
pub fn policy(
    section: &SamplingSection,
    n: usize,
    lambda: &DVector<f64>,
) -> Result<(Box<dyn SamplingPolicy>, PolicyFigures), super::SimulationError> {
    match section {
        SamplingSection::GammaD {
            t_min,
            t_max,
            delta,
            p: pm,
            rho,
            comparison,
        } => {
            let g = GammaD::new(
                pm.to_matrix(n)?,
                lambda.clone(),
                GammaDParams {
                    t_min: *t_min,
                    t_max: *t_max,
                    delta: *delta,
                    rho: *rho,
                    comparison: *comparison,
                },
            )?;
            let info = PolicyFigures::GammaD {
                rho_0_per_s: g.rho_0(),
                rho_per_s: g.rho(),
                t_min_s: t_min.as_secs_f64(),
                t_max_s: t_max.as_secs_f64(),
                delta_s: delta.as_secs_f64(),
            };
            Ok((Box::new(g), info))
        }
        SamplingSection::Fsp { period } => Ok((
            Box::new(Fsp::new(*period)?),
            PolicyFigures::Fsp {
                period_s: period.as_secs_f64(),
            },
        )),
    }
}
