//! `haulmon road`: the road response to a tire load, by layered elastic theory or the finite-element road.

mod analysis;
mod triaxial;
mod vtu;

use std::path::PathBuf;

use anyhow::Context as _;
use clap::{Args, ValueEnum};

use super::{within, ConfigFile, List};
use analysis::{
    Category, FeOptions, MeshLevel, Method, OrderingChoice, PatchShape, RoadOptions, SideSupport,
    SolverChoice, SweepName,
};

/// `--sweep NAME=V1,V2,...`.
#[derive(Clone)]
struct Sweep {
    name: SweepName,
    /// The name as given, for the table's heading.
    label: String,
    values: Vec<f64>,
}

impl std::str::FromStr for Sweep {
    type Err = String;
    fn from_str(spec: &str) -> Result<Sweep, String> {
        let (label, list) = spec
            .split_once('=')
            .ok_or_else(|| format!("`{spec}`: expected NAME=V1,V2,..."))?;
        let name = SweepName::from_str(label, false).map_err(|_| {
            format!("`{label}`: use wearing-e, base-e, subbase-e, subgrade-e or payload")
        })?;
        let List(values) = list.parse::<List<f64>>()?;
        if values.len() > super::MAX_SWEEP_VALUES {
            return Err(format!(
                "`{label}`: at most {} values",
                super::MAX_SWEEP_VALUES
            ));
        }
        Ok(Sweep {
            name,
            label: label.to_string(),
            values,
        })
    }
}

#[derive(Args)]
pub struct RoadArgs {
    /// A [road_sections] name.
    #[arg(long, default_value = "seed")]
    section: String,
    /// Layers instead of a named section, top down: `t:E:nu[:rho:c:phi:psi],...` (m, MPa, -, kg/m³,
    /// kPa, degrees); fe-mc needs all seven fields per layer.
    #[arg(long, conflicts_with = "section")]
    layers: Option<String>,
    /// Tire load, kN (default: --dfc x the truck's maximum static tire load).
    #[arg(long, value_parser = within(0.1, 1e5))]
    load_kn: Option<f64>,
    #[arg(long, default_value_t = 1.0, value_parser = within(0.01, 10.0))]
    dfc: f64,
    #[arg(long, default_value = "797F")]
    truck: String,
    #[arg(long, default_value_t = 820.0, value_parser = within(50.0, 5000.0))]
    inflation_kpa: f64,
    /// Centre distance of a second tire of a dual set, m.
    #[arg(long, value_parser = within(0.1, 10.0))]
    dual_spacing_m: Option<f64>,
    /// Haul road category for the limiting vertical strain (seed Table 2.1).
    #[arg(long, value_enum, default_value_t = Category::II)]
    category: Category,
    /// A rigid base under the last layer instead of an elastic half-space.
    #[arg(long)]
    rigid_bottom: bool,
    /// The road model: layered elastic theory or 3-D finite elements (elastic or Mohr-Coulomb).
    #[arg(long, value_enum, default_value_t = Method::Layered)]
    method: Method,
    /// Finite-element mesh: coarse, medium or fine (0.6 / 0.3 / 0.15 m elements under the tire, graded
    /// away from it) or uniform (0.3 m everywhere, as the seed's own mesh).
    #[arg(long, value_enum, default_value_t = MeshLevel::Medium)]
    mesh: MeshLevel,
    /// Finite elements: the road block modelled, length along the road and width, m (at most 120,000 elements).
    #[arg(long, default_value_t = 100.0, value_parser = within(1.0, 500.0))]
    length_m: f64,
    #[arg(long, default_value_t = 15.0, value_parser = within(1.0, 500.0))]
    width_m: f64,
    /// Finite elements: the far sides `fixed` (seed 5.7) or on `rollers` (normal displacement only).
    #[arg(long, value_enum, default_value_t = SideSupport::Fixed)]
    sides: SideSupport,
    /// Finite elements: the bottom `fixed` (seed 5.7) or on `rollers`.
    #[arg(long, value_enum, default_value_t = SideSupport::Fixed)]
    bottom: SideSupport,
    /// Finite elements: contact patch.
    #[arg(long, value_enum, default_value_t = PatchShape::Circle)]
    patch: PatchShape,
    /// Finite elements: linear solver.
    #[arg(long, value_enum, default_value_t = SolverChoice::Auto)]
    solver: SolverChoice,
    /// Finite elements: the direct solver's elimination order.
    #[arg(long, value_enum, default_value_t = OrderingChoice::NestedDissection)]
    ordering: OrderingChoice,
    /// Finite elements: write the field as a VTK unstructured grid (.vtu) for ParaView.
    #[arg(long)]
    vtu: Option<PathBuf>,
    /// Triaxial test: confining stresses, kPa (compression positive); 1 to 50 values, each 0 to 100,000.
    #[arg(long, default_value = "0,100,300")]
    confining_kpa: List<f64>,
    /// Triaxial test: the axial strain it is driven to, %, in 2,000 steps.
    #[arg(long, default_value_t = 5.0, value_parser = within(0.01, 50.0))]
    axial_strain_pct: f64,
    /// Run once per value and print a table: NAME=V1,V2,... with NAME wearing-e, base-e, subbase-e,
    /// subgrade-e (MPa) or payload (% of rated).
    #[arg(long)]
    sweep: Option<Sweep>,
    #[command(flatten)]
    config: ConfigFile,
    #[arg(long)]
    json: bool,
}

/// The most values of a `--sweep` with a finite-element method (layered elastic theory takes the
/// commands' 50).
const MAX_FE_SWEEP_VALUES: usize = 10;

impl RoadArgs {
    pub fn run(self) -> anyhow::Result<()> {
        anyhow::ensure!(
            self.vtu.is_none() || self.method != Method::Layered,
            "--vtu needs a finite-element method (fe-elastic or fe-mc)"
        );
        let mut config = self.config.load()?;
        super::Inputs::default()
            .config(&self.config, &config)
            .refuse_outputs(
                &super::output("--vtu", self.vtu.as_deref())
                    .into_iter()
                    .collect::<Vec<_>>(),
            )?;
        let mut section = self.section;
        if let Some(spec) = &self.layers {
            let custom = analysis::parse_layers(spec)?;
            section = "--layers".to_string();
            config.road_sections.insert(section.clone(), custom);
        }
        let options = RoadOptions {
            section,
            load_kn: self.load_kn,
            dfc: self.dfc,
            truck: self.truck,
            inflation_kpa: self.inflation_kpa,
            dual_spacing_m: self.dual_spacing_m,
            category: self.category,
            rigid_bottom: self.rigid_bottom,
            method: self.method,
            fe: FeOptions {
                mesh: self.mesh,
                length_m: self.length_m,
                width_m: self.width_m,
                sides: self.sides,
                bottom: self.bottom,
                patch: self.patch,
                solver: self.solver,
                ordering: self.ordering,
            },
        };
        if self.method == Method::Triaxial && self.sweep.is_none() {
            anyhow::ensure!(self.vtu.is_none(), "--vtu needs a finite-element method");
            let section = config
                .road_sections
                .get(&options.section)
                .with_context(|| format!("unknown road section `{}`", options.section))?;
            let rows = triaxial::run(
                &options.section,
                section,
                &self.confining_kpa.0,
                self.axial_strain_pct,
            )?;
            if self.json {
                say!("{}\n", serde_json::to_string_pretty(&rows)?)?;
            } else {
                say!("{}", triaxial::table(&options.section, &rows))?;
            }
            return Ok(());
        }
        if let Some(sweep) = self.sweep {
            anyhow::ensure!(
                self.vtu.is_none(),
                "--vtu writes one field; leave it out of a --sweep"
            );
            // Each value is a finite-element solve: 50 on the fine mesh took 84 s (found from outside).
            anyhow::ensure!(
                self.method == Method::Layered || sweep.values.len() <= MAX_FE_SWEEP_VALUES,
                "--sweep with a finite-element method: at most {MAX_FE_SWEEP_VALUES} values (each is a solve)"
            );
            let rows = analysis::sweep(&config, &options, sweep.name.into(), &sweep.values)?;
            if self.json {
                say!("{}\n", serde_json::to_string_pretty(&rows)?)?;
            } else {
                say!("{}", analysis::sweep_table(&sweep.label, &rows))?;
            }
            return Ok(());
        }
        let analysis = analysis::analyse(&config, &options)?;
        if let (Some(path), Some(field)) = (&self.vtu, &analysis.field) {
            vtu::write_file(path, field).with_context(|| format!("writing {}", path.display()))?;
        }
        if self.json {
            say!("{}\n", serde_json::to_string_pretty(&analysis.report)?)?;
        } else {
            say!("{}", analysis.report.human())?;
        }
        Ok(())
    }
}
