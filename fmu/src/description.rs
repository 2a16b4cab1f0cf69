//! `modelDescription.xml` generated from a model's [`ModelInfo`] and variable table, and the
//! GUID derived from that content.
//!
//! The GUID is a 128-bit FNV-1a hash of the XML rendered with an empty GUID, written as
//! `{xxxxxxxx-xxxx-xxxx-xxxx-xxxxxxxxxxxx}`: any change to a variable, unit, start value or
//! capability changes it, and the same model always gets the same GUID. The shared library
//! computes it again in `fmi2Instantiate` and refuses any other.

use crate::logger::Category;
use crate::model::ModelInfo;
use crate::variables::{Causality, EnumType, Kind, Variability, Variable};
use std::fmt::Write;

/// Units used by the models, with their SI base-unit exponents.
pub const UNITS: &[(&str, &[(&str, i32)])] = &[
    ("rad", &[("rad", 1)]),
    ("rad/s", &[("rad", 1), ("s", -1)]),
    ("N.m", &[("kg", 1), ("m", 2), ("s", -2)]),
    ("N.m/rad", &[("kg", 1), ("m", 2), ("s", -2), ("rad", -1)]),
    ("N.m.s/rad", &[("kg", 1), ("m", 2), ("s", -1), ("rad", -1)]),
    ("kg.m2", &[("kg", 1), ("m", 2)]),
    ("rad.s", &[("rad", 1), ("s", 1)]),
    ("s", &[("s", 1)]),
    ("1/s", &[("s", -1)]),
];

fn esc(s: &str) -> String {
    let mut o = String::with_capacity(s.len());
    for ch in s.chars() {
        match ch {
            '&' => o.push_str("&amp;"),
            '<' => o.push_str("&lt;"),
            '>' => o.push_str("&gt;"),
            '"' => o.push_str("&quot;"),
            '\'' => o.push_str("&apos;"),
            c => o.push(c),
        }
    }
    o
}

/// A real number as XML text that reads back to the same `f64`.
fn num(x: f64) -> String {
    if x == x.trunc() && x.abs() < 1e15 {
        format!("{x:.1}")
    } else if (1e-4..1e15).contains(&x.abs()) {
        format!("{x}")
    } else {
        format!("{x:e}")
    }
}

fn causality(c: Causality) -> &'static str {
    match c {
        Causality::Parameter => "parameter",
        Causality::Input => "input",
        Causality::Output => "output",
    }
}

fn variability(v: Variability) -> &'static str {
    match v {
        Variability::Fixed => "fixed",
        Variability::Tunable => "tunable",
        Variability::Discrete => "discrete",
        Variability::Continuous => "continuous",
    }
}

fn index_list(vrs: &[u32]) -> String {
    vrs.iter()
        .map(|vr| (vr + 1).to_string())
        .collect::<Vec<_>>()
        .join(" ")
}

fn render(info: &ModelInfo, vars: &[Variable], guid: &str) -> String {
    let mut x = String::new();
    let w = &mut x;
    let _ = writeln!(w, r#"<?xml version="1.0" encoding="UTF-8"?>"#);
    let _ = writeln!(
        w,
        r#"<fmiModelDescription fmiVersion="2.0" modelName="{}" guid="{}" description="{}" version="{v}" generationTool="ofpid-fmu {v}" variableNamingConvention="structured">"#,
        esc(&info.model_name),
        esc(guid),
        esc(&info.description),
        v = env!("CARGO_PKG_VERSION")
    );
    let _ = writeln!(
        w,
        r#"  <CoSimulation modelIdentifier="{}" needsExecutionTool="false" canHandleVariableCommunicationStepSize="true" canInterpolateInputs="false" maxOutputDerivativeOrder="0" canRunAsynchronuously="false" canBeInstantiatedOnlyOncePerProcess="false" canNotUseMemoryManagementFunctions="true" canGetAndSetFMUstate="true" canSerializeFMUstate="true" providesDirectionalDerivative="false"/>"#,
        esc(&info.model_identifier)
    );
    let used: Vec<&str> = UNITS
        .iter()
        .map(|(u, _)| *u)
        .filter(|u| {
            vars.iter()
                .any(|v| matches!(v.kind, Kind::Real { unit: Some(x), .. } if x == *u))
        })
        .collect();
    if !used.is_empty() {
        let _ = writeln!(w, "  <UnitDefinitions>");
        for (name, base) in UNITS.iter().filter(|(u, _)| used.contains(u)) {
            let attrs: String = base.iter().map(|(b, e)| format!(r#" {b}="{e}""#)).collect();
            let _ = writeln!(
                w,
                r#"    <Unit name="{}"><BaseUnit{attrs}/></Unit>"#,
                esc(name)
            );
        }
        let _ = writeln!(w, "  </UnitDefinitions>");
    }
    let mut types: Vec<&EnumType> = Vec::new();
    for v in vars {
        if let Kind::Enumeration { declared, .. } = v.kind {
            if !types.iter().any(|t| t.name == declared.name) {
                types.push(declared);
            }
        }
    }
    if !types.is_empty() {
        let _ = writeln!(w, "  <TypeDefinitions>");
        for t in types {
            let _ = writeln!(w, r#"    <SimpleType name="{}">"#, esc(t.name));
            let _ = writeln!(w, "      <Enumeration>");
            for (i, (name, description)) in t.items.iter().enumerate() {
                let _ = writeln!(
                    w,
                    r#"        <Item name="{}" value="{}" description="{}"/>"#,
                    esc(name),
                    i + 1,
                    esc(description)
                );
            }
            let _ = writeln!(w, "      </Enumeration>");
            let _ = writeln!(w, "    </SimpleType>");
        }
        let _ = writeln!(w, "  </TypeDefinitions>");
    }
    let _ = writeln!(w, "  <LogCategories>");
    for c in Category::ALL {
        let _ = writeln!(
            w,
            r#"    <Category name="{}" description="{}"/>"#,
            c.name(),
            esc(c.description())
        );
    }
    let _ = writeln!(w, "  </LogCategories>");
    let d = &info.default_experiment;
    let _ = writeln!(
        w,
        r#"  <DefaultExperiment startTime="{}" stopTime="{}" stepSize="{}"/>"#,
        num(d.start_time),
        num(d.stop_time),
        num(d.step_size)
    );
    let _ = writeln!(w, "  <ModelVariables>");
    for v in vars {
        let initial = match (v.causality, v.variability) {
            (Causality::Output, _) => r#" initial="calculated""#,
            _ => "",
        };
        let _ = writeln!(
            w,
            r#"    <ScalarVariable name="{}" valueReference="{}" description="{}" causality="{}" variability="{}"{initial}>"#,
            esc(&v.name),
            v.vr,
            esc(&v.description),
            causality(v.causality),
            variability(v.variability)
        );
        let body = match v.kind {
            Kind::Real { unit, start } => {
                let u = unit
                    .map(|u| format!(r#" unit="{}""#, esc(u)))
                    .unwrap_or_default();
                let s = start
                    .map(|s| format!(r#" start="{}""#, num(s)))
                    .unwrap_or_default();
                format!("<Real{u}{s}/>")
            }
            Kind::Integer { start, min } => {
                format!(
                    "<Integer{}{}/>",
                    min.map(|m| format!(r#" min="{m}""#)).unwrap_or_default(),
                    start
                        .map(|s| format!(r#" start="{s}""#))
                        .unwrap_or_default()
                )
            }
            Kind::Boolean { start } => {
                format!(
                    "<Boolean{}/>",
                    start
                        .map(|s| format!(r#" start="{s}""#))
                        .unwrap_or_default()
                )
            }
            Kind::Enumeration { declared, start } => {
                format!(
                    r#"<Enumeration declaredType="{}"{}/>"#,
                    esc(declared.name),
                    start
                        .map(|s| format!(r#" start="{s}""#))
                        .unwrap_or_default()
                )
            }
        };
        let _ = writeln!(w, "      {body}");
        let _ = writeln!(w, "    </ScalarVariable>");
    }
    let _ = writeln!(w, "  </ModelVariables>");
    let _ = writeln!(w, "  <ModelStructure>");
    let outputs: Vec<&Variable> = vars
        .iter()
        .filter(|v| v.causality == Causality::Output)
        .collect();
    if !outputs.is_empty() {
        let _ = writeln!(w, "    <Outputs>");
        for v in &outputs {
            let kinds = vec!["dependent"; v.output_dependencies.len()].join(" ");
            let _ = writeln!(
                w,
                r#"      <Unknown index="{}" dependencies="{}" dependenciesKind="{kinds}"/>"#,
                v.vr + 1,
                index_list(&v.output_dependencies)
            );
        }
        let _ = writeln!(w, "    </Outputs>");
        let _ = writeln!(w, "    <InitialUnknowns>");
        for v in &outputs {
            let kinds = vec!["dependent"; v.initial_dependencies.len()].join(" ");
            let _ = writeln!(
                w,
                r#"      <Unknown index="{}" dependencies="{}" dependenciesKind="{kinds}"/>"#,
                v.vr + 1,
                index_list(&v.initial_dependencies)
            );
        }
        let _ = writeln!(w, "    </InitialUnknowns>");
    }
    let _ = writeln!(w, "  </ModelStructure>");
    let _ = writeln!(w, "</fmiModelDescription>");
    x
}

fn fnv1a_128(data: &[u8]) -> u128 {
    const OFFSET: u128 = 0x6c62272e07bb014262b821756295c58d;
    const PRIME: u128 = 0x0000000001000000000000000000013B;
    let mut h = OFFSET;
    for b in data {
        h ^= *b as u128;
        h = h.wrapping_mul(PRIME);
    }
    h
}

/// The GUID of a model: a hash of its description's content.
pub fn guid(info: &ModelInfo, vars: &[Variable]) -> String {
    let h = fnv1a_128(render(info, vars, "").as_bytes());
    let s = format!("{h:032x}");
    format!(
        "{{{}-{}-{}-{}-{}}}",
        &s[0..8],
        &s[8..12],
        &s[12..16],
        &s[16..20],
        &s[20..32]
    )
}

/// The complete `modelDescription.xml`, GUID included.
pub fn model_description(info: &ModelInfo, vars: &[Variable]) -> String {
    render(info, vars, &guid(info, vars))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn numbers_read_back_exactly() {
        for x in [
            0.0,
            1.0,
            -2.0,
            0.001,
            std::f64::consts::FRAC_PI_4,
            1e-300,
            123456.789,
            7.17,
        ] {
            assert_eq!(num(x).parse::<f64>().unwrap(), x, "{}", num(x));
        }
        assert_eq!(esc(r#"a<b>&"'"#), "a&lt;b&gt;&amp;&quot;&apos;");
    }

    /// SI exponents of a declared unit, in a fixed order (kg, m, s, rad).
    fn exponents(unit: &str) -> [i32; 4] {
        let (_, base) = UNITS
            .iter()
            .find(|(u, _)| *u == unit)
            .unwrap_or_else(|| panic!("unit {unit} is not declared"));
        let mut e = [0; 4];
        for (b, x) in base.iter() {
            let i = ["kg", "m", "s", "rad"].iter().position(|n| n == b).unwrap();
            e[i] += x;
        }
        e
    }

    fn unit_of(vars: &[Variable], name: &str) -> &'static str {
        match vars.iter().find(|v| v.name == name).map(|v| v.kind) {
            Some(Kind::Real { unit: Some(u), .. }) => u,
            other => panic!("{name}: no unit ({other:?})"),
        }
    }

    /// Every gain times the signal it multiplies is a torque, so a unit-checking importer
    /// (the FMI BaseUnit has `rad`) finds `tau = kd * v` and `theta6 * qdot` consistent.
    #[test]
    fn gains_times_their_signals_are_torques() {
        let torque = exponents("N.m");
        let times = |a: &str, b: &str| {
            let (x, y) = (exponents(a), exponents(b));
            [x[0] + y[0], x[1] + y[1], x[2] + y[2], x[3] + y[3]]
        };
        let ctrl = crate::controller::variables(2);
        for (gain, signal) in [("kp[1]", "rad"), ("ki[2]", "rad"), ("kd[1]", "rad/s")] {
            assert_eq!(times(unit_of(&ctrl, gain), signal), torque, "{gain}");
        }
        let arm = crate::arm::variables();
        for gain in ["theta6", "theta7"] {
            assert_eq!(times(unit_of(&arm, gain), "rad/s"), torque, "{gain}");
        }
        for name in [
            "theta4",
            "theta5",
            "theta8_positive",
            "theta9",
            "theta8_negative",
        ] {
            assert_eq!(exponents(unit_of(&arm, name)), torque, "{name}");
        }
    }
}
