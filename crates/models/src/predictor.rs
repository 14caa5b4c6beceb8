//! Strut-pressure predictors: a fitted MLR model in the seed's form (eqs 4.28, 4.29), chosen by truck model
//! and load state. Inputs in the seed's units (ERRATA 8): service hours `sh` (h), payload `p` (US short
//! tons), ground speed `gs` (mph); output: strut pressure `sp` in kPa, read here as the mean of the four
//! struts (the seed does not say; the mean of four is the reading that matches Table 6.1's means).

use serde::{Deserialize, Serialize};

use super::regression::Fit;

/// The predictor variables, in the order of the seed's model forms.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Var {
    Sh,
    P,
    Gs,
}

impl Var {
    pub fn name(self) -> &'static str {
        match self {
            Var::Sh => "sh",
            Var::P => "p",
            Var::Gs => "gs",
        }
    }
}

/// Inputs of one prediction, in the seed's units.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Inputs {
    pub sh_h: f64,
    pub p_short_tons: f64,
    pub gs_mph: f64,
}

impl Inputs {
    fn get(&self, v: Var) -> f64 {
        match v {
            Var::Sh => self.sh_h,
            Var::P => self.p_short_tons,
            Var::Gs => self.gs_mph,
        }
    }
}

/// Centring constants of the interaction terms (JMP centres on the fitting data's means).
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Centres {
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub sh: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub p: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub gs: Option<f64>,
}

impl Centres {
    pub fn get(&self, v: Var) -> Option<f64> {
        match v {
            Var::Sh => self.sh,
            Var::P => self.p,
            Var::Gs => self.gs,
        }
    }
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PredictorTerm {
    /// One factor: a main effect (raw); several: the product of the centred factors.
    pub factors: Vec<Var>,
    pub estimate: f64,
}

/// A predictor that cannot be used as given.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum PredictorError {
    #[error("load_state must be \"loaded\" or \"empty\", got `{0}`")]
    LoadState(String),
    #[error("rmse_kpa must be a positive number")]
    Rmse,
    #[error("a term needs at least one factor")]
    EmptyTerm,
    #[error("interaction term uses `{0}` but centres has no `{0}`")]
    NoCentre(&'static str),
    #[error("unknown predictor variable `{0}`")]
    UnknownVariable(String),
    #[error("{0} must be a finite number")]
    NotFinite(&'static str),
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Predictor {
    pub truck_model: String,
    /// "loaded" or "empty".
    pub load_state: String,
    /// Where the coefficients come from.
    pub source: String,
    pub intercept: f64,
    pub centres: Centres,
    pub terms: Vec<PredictorTerm>,
    /// The model's root mean square error, kPa: the residual alert scale.
    pub rmse_kpa: f64,
    /// Mean strut pressure of the fitting data, kPa, where known (seed Table 6.1).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub mean_sp_kpa: Option<f64>,
}

impl Predictor {
    /// Predicted strut pressure, kPa.
    pub fn predict(&self, x: &Inputs) -> f64 {
        let mut sp = self.intercept;
        for t in &self.terms {
            let v = if t.factors.len() == 1 {
                x.get(t.factors[0])
            } else {
                t.factors
                    .iter()
                    .map(|&f| x.get(f) - self.centres.get(f).unwrap_or(0.0))
                    .product()
            };
            sp += t.estimate * v;
        }
        sp
    }

    /// The inputs at the centring constants (the fitting data's means); variables without a centre take 0.
    pub fn mean_inputs(&self) -> Inputs {
        Inputs {
            sh_h: self.centres.sh.unwrap_or(0.0),
            p_short_tons: self.centres.p.unwrap_or(0.0),
            gs_mph: self.centres.gs.unwrap_or(0.0),
        }
    }

    /// Problems that make the predictor unusable.
    pub fn check(&self) -> Result<(), PredictorError> {
        if self.load_state != "loaded" && self.load_state != "empty" {
            return Err(PredictorError::LoadState(self.load_state.clone()));
        }
        if !(self.rmse_kpa.is_finite() && self.rmse_kpa > 0.0) {
            return Err(PredictorError::Rmse);
        }
        // A NaN or infinite coefficient would make every residual NaN: no alert, ever, and no error.
        let finite = |v: Option<f64>| v.is_none_or(f64::is_finite);
        if !self.intercept.is_finite() {
            return Err(PredictorError::NotFinite("intercept"));
        }
        if !self.terms.iter().all(|t| t.estimate.is_finite()) {
            return Err(PredictorError::NotFinite("every term's estimate"));
        }
        if ![
            self.centres.sh,
            self.centres.p,
            self.centres.gs,
            self.mean_sp_kpa,
        ]
        .into_iter()
        .all(finite)
        {
            return Err(PredictorError::NotFinite("every centre and mean_sp_kpa"));
        }
        for t in &self.terms {
            if t.factors.is_empty() {
                return Err(PredictorError::EmptyTerm);
            }
            if t.factors.len() > 1 {
                for f in &t.factors {
                    if self.centres.get(*f).is_none() {
                        return Err(PredictorError::NoCentre(f.name()));
                    }
                }
            }
        }
        Ok(())
    }

    /// A predictor from a fit whose variables are named `sh`, `p`, `gs` (any subset, in any order).
    pub fn from_fit(
        fit: &Fit,
        truck_model: &str,
        load_state: &str,
        source: &str,
    ) -> Result<Predictor, PredictorError> {
        let var_of = |name: &str| match name {
            "sh" => Ok(Var::Sh),
            "p" => Ok(Var::P),
            "gs" => Ok(Var::Gs),
            other => Err(PredictorError::UnknownVariable(other.to_string())),
        };
        let mut centres = Centres::default();
        for (name, c) in fit.names.iter().zip(&fit.centres) {
            match var_of(name)? {
                Var::Sh => centres.sh = Some(*c),
                Var::P => centres.p = Some(*c),
                Var::Gs => centres.gs = Some(*c),
            }
        }
        let terms = fit
            .terms
            .iter()
            .zip(&fit.estimates[1..])
            .map(|(t, e)| {
                Ok(PredictorTerm {
                    factors: t
                        .0
                        .iter()
                        .map(|&i| var_of(&fit.names[i]))
                        .collect::<Result<_, PredictorError>>()?,
                    estimate: e.estimate,
                })
            })
            .collect::<Result<Vec<_>, PredictorError>>()?;
        Ok(Predictor {
            truck_model: truck_model.to_string(),
            load_state: load_state.to_string(),
            source: source.to_string(),
            intercept: fit.estimates[0].estimate,
            centres,
            terms,
            rmse_kpa: fit.rmse,
            mean_sp_kpa: None,
        })
    }
}

/// `base` with every predictor of `overrides` replacing the one for the same truck model and load state
/// (or added, when there is none).
pub fn merge_predictors(base: &[Predictor], overrides: &[Predictor]) -> Vec<Predictor> {
    let mut out: Vec<Predictor> = base
        .iter()
        .filter(|b| {
            !overrides
                .iter()
                .any(|o| o.truck_model == b.truck_model && o.load_state == b.load_state)
        })
        .cloned()
        .collect();
    out.extend(overrides.iter().cloned());
    out
}

/// A predictor file as `haulmon fit` writes it: `[[predictors]]` tables.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PredictorFile {
    pub predictors: Vec<Predictor>,
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn interactions_use_centred_factors() {
        let p = Predictor {
            truck_model: "X".into(),
            load_state: "loaded".into(),
            source: "test".into(),
            intercept: 100.0,
            centres: Centres {
                sh: Some(10.0),
                p: Some(200.0),
                gs: Some(20.0),
            },
            terms: vec![
                PredictorTerm {
                    factors: vec![Var::P],
                    estimate: 2.0,
                },
                PredictorTerm {
                    factors: vec![Var::Sh, Var::Gs],
                    estimate: 0.5,
                },
            ],
            rmse_kpa: 1.0,
            mean_sp_kpa: None,
        };
        let x = Inputs {
            sh_h: 12.0,
            p_short_tons: 210.0,
            gs_mph: 25.0,
        };
        assert_eq!(p.predict(&x), 100.0 + 2.0 * 210.0 + 0.5 * (2.0 * 5.0));
    }
}
