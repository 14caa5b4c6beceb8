//! The fit of `haulmon fit`: refit the seed's MLR strut-pressure models on a mine's own logs (seed 4.11.4, 6.3.3).
//!
//! Reads logs through the same ingest as replay (same validation, same rejections), keeps the samples of
//! one truck model and load state (and, by default, the gears in `mlr.gears`), and fits the seed's form:
//! loaded sp ~ P, gs, sh with all two- and three-way interactions (eq 4.28); empty sp ~ gs, sh, sh x gs
//! (eq 4.29), in the seed's units (US short tons, mph, hours; sp = mean of the four struts, kPa). Terms with
//! p > alpha are removed by hierarchical backward elimination unless asked not to.

use std::fmt::Write as _;
use std::path::PathBuf;
use std::sync::Arc;

use serde::Serialize;

use haulmon_core::config::{Config, MPS_PER_MPH, TONNE_PER_SHORT_TON};
use haulmon_core::fleet::Fleet;
use haulmon_core::sample::LoadState;
use haulmon_ingest::csv::{LogError, RowSchema};
use haulmon_ingest::{Item, LogMerge};
use haulmon_models::predictor::Predictor;
use haulmon_models::regression::{
    backward_eliminate, fit, full_factorial, Data, Fit, RegressionError,
};

#[derive(Debug, thiserror::Error)]
pub enum FitError {
    #[error(transparent)]
    Log(#[from] LogError),
    #[error("truck model `{0}` is not configured")]
    UnknownModel(String),
    #[error("no accepted samples of {model} {state} in gears {gears:?} with service hours (read {read} rows)")]
    NoData {
        model: String,
        state: &'static str,
        gears: Vec<i8>,
        read: u64,
    },
    #[error("fit failed: {0}")]
    Regression(#[from] RegressionError),
    #[error(transparent)]
    Predictor(#[from] haulmon_models::predictor::PredictorError),
}

pub struct FitOptions {
    pub truck_model: String,
    pub state: LoadState,
    /// Gears to use; `None` takes `mlr.gears` from the config ([] = all).
    pub gears: Option<Vec<i8>>,
    pub alpha: f64,
    pub eliminate: bool,
}

#[derive(Debug, Serialize)]
pub struct FitReport {
    pub truck_model: String,
    pub load_state: &'static str,
    pub gears: Vec<i8>,
    pub rows_read: u64,
    pub rows_rejected: u64,
    pub rows_used: usize,
    /// Terms removed by backward elimination, in order.
    pub dropped: Vec<String>,
    pub fit: Fit,
    pub predictor: Predictor,
}

pub fn fit_logs(
    config: &Config,
    logs: &[PathBuf],
    opts: &FitOptions,
) -> Result<FitReport, FitError> {
    if !config.truck_models.contains_key(&opts.truck_model) {
        return Err(FitError::UnknownModel(opts.truck_model.clone()));
    }
    let fleet = Arc::new(Fleet::from_config(config));
    let model_idx = fleet
        .model_names
        .iter()
        .position(|m| m == &opts.truck_model)
        .expect("checked above");
    let gears = opts
        .gears
        .clone()
        .unwrap_or_else(|| config.mlr.gears.clone());
    let loaded = opts.state == LoadState::Loaded;
    let mut data = if loaded {
        Data::new(&["sh", "p", "gs"])
    } else {
        Data::new(&["sh", "gs"])
    };
    let schema = Arc::new(RowSchema::new(config, fleet.clone()));
    let mut merge = LogMerge::open(logs, schema)?;
    let (mut read, mut rejected) = (0u64, 0u64);
    while let Some(item) = merge.next_item()? {
        read += 1;
        let s = match item {
            Item::Accepted(s) => s,
            Item::Rejected(_) => {
                rejected += 1;
                continue;
            }
        };
        if fleet.truck_model[s.truck as usize] != model_idx
            || s.load() != opts.state
            || (!gears.is_empty() && !gears.contains(&s.gear))
            || s.service_hours_h.is_nan()
        {
            continue;
        }
        let sp = s.strut_kpa.iter().map(|&v| v as f64).sum::<f64>() / 4.0;
        let gs = s.speed_mps as f64 / MPS_PER_MPH;
        if loaded {
            data.push(
                &[
                    s.service_hours_h,
                    s.payload_t as f64 / TONNE_PER_SHORT_TON,
                    gs,
                ],
                sp,
            );
        } else {
            data.push(&[s.service_hours_h, gs], sp);
        }
    }
    for (file, why) in &merge.unusable_files {
        eprintln!(
            "haulmon: warning: {} is not a usable log ({})",
            crate::commands::escape_controls(file),
            crate::commands::escape_controls(why)
        );
    }
    if data.is_empty() {
        return Err(FitError::NoData {
            model: opts.truck_model.clone(),
            state: opts.state.as_str(),
            gears,
            read,
        });
    }
    let terms = full_factorial(data.names.len());
    let (result, dropped) = if opts.eliminate {
        backward_eliminate(&data, &terms, opts.alpha)?
    } else {
        (fit(&data, &terms)?, Vec::new())
    };
    let source = format!(
        "haulmon fit on {} rows from {} log file(s)",
        data.len(),
        logs.len()
    );
    let mut predictor =
        Predictor::from_fit(&result, &opts.truck_model, opts.state.as_str(), &source)?;
    predictor.mean_sp_kpa = Some(data.y.iter().sum::<f64>() / data.len() as f64);
    Ok(FitReport {
        truck_model: opts.truck_model.clone(),
        load_state: opts.state.as_str(),
        gears,
        rows_read: read,
        rows_rejected: rejected,
        rows_used: data.len(),
        dropped,
        fit: result,
        predictor,
    })
}

/// `v` with `digits` significant digits, plain or scientific as fits a table column.
fn sig(v: f64, digits: usize) -> String {
    if v == 0.0 || !v.is_finite() {
        return format!("{v}");
    }
    let mag = v.abs().log10().floor() as i32;
    if (-4..6).contains(&mag) {
        let decimals = (digits as i32 - 1 - mag).max(0) as usize;
        format!("{v:.decimals$}")
    } else {
        format!("{v:.prec$e}", prec = digits - 1)
    }
}

impl FitReport {
    /// The parameter table in the layout of seed Tables 6.4 / 6.5, and the fit statistics (Table 6.2).
    pub fn human(&self) -> String {
        let f = &self.fit;
        let mut s = String::new();
        let _ = writeln!(
            s,
            "CAT {} {}: {} samples used (gears {}), {} rows read, {} rejected",
            self.truck_model,
            self.load_state,
            self.rows_used,
            if self.gears.is_empty() {
                "all".to_string()
            } else {
                format!("{:?}", self.gears)
            },
            self.rows_read,
            self.rows_rejected
        );
        if !self.dropped.is_empty() {
            let _ = writeln!(
                s,
                "dropped by backward elimination: {}",
                self.dropped.join(", ")
            );
        }
        let _ = writeln!(
            s,
            "\n{:<40} {:>13} {:>12} {:>9} {:>10} {:>13} {:>13}",
            "Term", "Estimate", "Std Error", "t Ratio", "Prob>|t|", "Lower 95%", "Upper 95%"
        );
        for e in &f.estimates {
            let p = if e.p_value < 1e-4 {
                "<.0001".to_string()
            } else {
                format!("{:.4}", e.p_value)
            };
            let _ = writeln!(
                s,
                "{:<40} {:>13} {:>12} {:>9.2} {:>10} {:>13} {:>13}",
                e.term,
                sig(e.estimate, 6),
                sig(e.std_error, 4),
                e.t_ratio,
                p,
                sig(e.lower_95, 6),
                sig(e.upper_95, 6)
            );
        }
        let _ = writeln!(
            s,
            "\nR^2 {:.1} %  (adjusted {:.1} %)   RMSE {:.1} kPa   MPE {:.1} %   F {:.1} on {} and {} dof, p {}",
            f.r_squared * 100.0,
            f.adj_r_squared * 100.0,
            f.rmse,
            f.mpe_pct,
            f.f_ratio,
            f.estimates.len() - 1,
            f.dof,
            if f.model_p_value < 1e-4 { "<.0001".to_string() } else { format!("{:.4}", f.model_p_value) }
        );
        s
    }
}

#[cfg(test)]
mod tests {
    use super::sig;

    #[test]
    fn significant_digit_formatting() {
        assert_eq!(sig(1948.41, 6), "1948.41");
        assert_eq!(sig(0.0008, 4), "0.0008000");
        assert_eq!(sig(-2.16e-5, 3), "-2.16e-5");
        assert_eq!(sig(169021.78, 6), "169022");
        assert_eq!(sig(15_000_000.0, 3), "1.50e7");
    }
}
