//! The finite-element road field as a VTK XML unstructured grid (.vtu, ASCII) for ParaView.
//!
//! Geometry: x along the road, y across it, z **up** (elevation = −depth, so ParaView shows the road the
//! right way up); the quarter block x, y >= 0 (reflect it in ParaView for the whole road). Point data:
//! `displacement_m` (from the tire, z up). Cell data: `layer` (0 = wearing course), `vertical_strain_microstrain`
//! (from the tire, compression positive), `von_mises_kpa` and `major_compressive_principal_kpa` (the stress the
//! tire adds), `total_stress_kpa` (geostatic + tire, tension positive, components XX YY ZZ XY YZ XZ with z up)
//! and `equivalent_plastic_strain`.

use std::io::{BufWriter, Write};
use std::path::Path;

use haulmon_models::fe::mohr_coulomb::{principal_values, von_mises};
use haulmon_models::fe::FeSolution;

pub fn write_file(path: &Path, s: &FeSolution) -> std::io::Result<()> {
    let mut w = BufWriter::new(std::fs::File::create(path)?);
    write(&mut w, s)?;
    w.flush()
}

pub fn write<W: Write>(w: &mut W, s: &FeSolution) -> std::io::Result<()> {
    let m = &s.mesh;
    let (nn, ne) = (m.node_count(), m.element_count());
    writeln!(w, r#"<?xml version="1.0"?>"#)?;
    writeln!(
        w,
        r#"<VTKFile type="UnstructuredGrid" version="1.0" byte_order="LittleEndian">"#
    )?;
    writeln!(w, "<UnstructuredGrid>")?;
    writeln!(w, r#"<Piece NumberOfPoints="{nn}" NumberOfCells="{ne}">"#)?;
    writeln!(w, "<Points>")?;
    writeln!(
        w,
        r#"<DataArray type="Float64" NumberOfComponents="3" format="ascii">"#
    )?;
    for n in 0..nn {
        let [x, y, z] = m.node_xyz(n);
        writeln!(w, "{x} {y} {}", -z)?;
    }
    writeln!(w, "</DataArray>\n</Points>")?;
    writeln!(w, "<Cells>")?;
    writeln!(
        w,
        r#"<DataArray type="Int64" Name="connectivity" format="ascii">"#
    )?;
    // VTK_HEXAHEDRON node order from the mesh's local order (x fastest, then y, then z).
    const VTK_ORDER: [usize; 8] = [0, 1, 3, 2, 4, 5, 7, 6];
    for e in 0..ne {
        let nodes = m.element_nodes(e);
        let ids: Vec<String> = VTK_ORDER.iter().map(|&l| nodes[l].to_string()).collect();
        writeln!(w, "{}", ids.join(" "))?;
    }
    writeln!(w, "</DataArray>")?;
    writeln!(
        w,
        r#"<DataArray type="Int64" Name="offsets" format="ascii">"#
    )?;
    for e in 0..ne {
        writeln!(w, "{}", 8 * (e + 1))?;
    }
    writeln!(w, "</DataArray>")?;
    writeln!(w, r#"<DataArray type="UInt8" Name="types" format="ascii">"#)?;
    for _ in 0..ne {
        writeln!(w, "12")?;
    }
    writeln!(w, "</DataArray>\n</Cells>")?;

    writeln!(w, r#"<PointData Vectors="displacement_m">"#)?;
    writeln!(
        w,
        r#"<DataArray type="Float64" Name="displacement_m" NumberOfComponents="3" format="ascii">"#
    )?;
    for d in &s.displacement {
        writeln!(w, "{:e} {:e} {:e}", d[0], d[1], -d[2])?;
    }
    writeln!(w, "</DataArray>\n</PointData>")?;

    writeln!(w, "<CellData>")?;
    scalar(
        w,
        "layer",
        "Int32",
        (0..ne).map(|e| m.element_layer(e).to_string()),
    )?;
    scalar(
        w,
        "vertical_strain_microstrain",
        "Float64",
        s.strain.iter().map(|e| format!("{:.3}", -e[2] * 1e6)),
    )?;
    scalar(
        w,
        "von_mises_kpa",
        "Float64",
        s.stress.iter().map(|t| format!("{:.3}", von_mises(t))),
    )?;
    scalar(
        w,
        "major_compressive_principal_kpa",
        "Float64",
        s.stress
            .iter()
            .map(|t| format!("{:.3}", -principal_values(t)[2])),
    )?;
    writeln!(
        w,
        r#"<DataArray type="Float64" Name="total_stress_kpa" NumberOfComponents="6" format="ascii">"#
    )?;
    for t in &s.total_stress {
        // Voigt [xx yy zz yz xz xy] with z down -> ParaView's XX YY ZZ XY YZ XZ with z up (yz, xz flip).
        writeln!(
            w,
            "{:.3} {:.3} {:.3} {:.3} {:.3} {:.3}",
            t[0], t[1], t[2], t[5], -t[3], -t[4]
        )?;
    }
    writeln!(w, "</DataArray>")?;
    scalar(
        w,
        "equivalent_plastic_strain",
        "Float64",
        s.plastic_strain.iter().map(|p| format!("{p:e}")),
    )?;
    writeln!(w, "</CellData>")?;
    writeln!(w, "</Piece>\n</UnstructuredGrid>\n</VTKFile>")
}

fn scalar<W: Write>(
    w: &mut W,
    name: &str,
    ty: &str,
    values: impl Iterator<Item = String>,
) -> std::io::Result<()> {
    writeln!(w, r#"<DataArray type="{ty}" Name="{name}" format="ascii">"#)?;
    for v in values {
        writeln!(w, "{v}")?;
    }
    writeln!(w, "</DataArray>")
}
