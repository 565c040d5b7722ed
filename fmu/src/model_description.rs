//! Both `modelDescription.xml` files, generated from a variable table
//! ([`crate::variables::Table`]), and the GUID / instantiation token that ties each file to the
//! binary (a hash of the file's own text, computed the same way at packing time and at
//! instantiation). The functions without a table are about the default one.

use std::fmt::Write;

use crate::variables::{table, Causality, Kind, Start, Table, Var, Variability, Variable, UNITS};

/// The `modelIdentifier`: the name of the shared library inside the FMU.
pub const MODEL_IDENTIFIER: &str = "linkavoid";

/// Which standard.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FmiVersion {
    V2,
    V3,
}

/// Log categories declared in both files (names from the FMI 3.0 standard's predefined set).
pub const LOG_CATEGORIES: &[(&str, &str)] = &[
    ("logEvents", "Calls and state changes of the instance"),
    ("logStatusWarning", "Calls that returned a warning"),
    (
        "logStatusError",
        "Calls that returned an error, with the reason",
    ),
    ("logStatusFatal", "Calls that failed unrecoverably"),
];

/// What each output is computed from (at the previous communication point; at initialization
/// from the current values). `None` means every input and parameter.
fn output_dependencies(var: Var) -> Option<&'static [Var]> {
    match var {
        // The distance needs neither the task nor the gains, only geometry and the cut-off.
        Var::MinDistance => Some(&[
            Var::Q,
            Var::NObstacles,
            Var::ObstacleCenter,
            Var::ObstacleRadius,
            Var::InfluenceDistance,
            Var::RobotFile,
        ]),
        _ => None,
    }
}

/// The knowns an output depends on, as variables.
fn dependency_vars<'t>(t: &'t Table, v: &Variable) -> Vec<&'t Variable> {
    match output_dependencies(v.var) {
        Some(vars) => vars.iter().map(|&d| t.get(d)).collect(),
        None => t
            .variables
            .iter()
            .filter(|d| matches!(d.causality, Causality::Input | Causality::Parameter))
            .collect(),
    }
}

/// The GUID (FMI 2) or instantiation token (FMI 3) of the default table.
pub fn token(version: FmiVersion) -> &'static str {
    token_of(table(), version)
}

/// The GUID (FMI 2) or instantiation token (FMI 3) of `t`'s model descriptions.
pub fn token_of(t: &'static Table, version: FmiVersion) -> &'static str {
    let cell = match version {
        FmiVersion::V2 => &t.tokens[0],
        FmiVersion::V3 => &t.tokens[1],
    };
    cell.get_or_init(|| uuid_from_hash(fnv1a_128(render(t, version, "", None).as_bytes())))
}

/// The default table's `modelDescription.xml` for `version` (see [`model_description_of`]).
pub fn model_description(version: FmiVersion, generated_at: Option<&str>) -> String {
    model_description_of(table(), version, generated_at)
}

/// `t`'s `modelDescription.xml` for `version`, stamped with `generated_at` (an ISO 8601 UTC
/// time, left out of the hash so that rebuilding does not change the token).
pub fn model_description_of(
    t: &'static Table,
    version: FmiVersion,
    generated_at: Option<&str>,
) -> String {
    render(t, version, token_of(t, version), generated_at)
}

/// FNV-1a, 128 bits: enough to tell two variable tables apart; not a security measure.
fn fnv1a_128(bytes: &[u8]) -> u128 {
    const OFFSET: u128 = 0x6c62272e07bb014262b821756295c58d;
    const PRIME: u128 = 0x0000000001000000000000000000013B;
    bytes
        .iter()
        .fold(OFFSET, |h, &b| (h ^ u128::from(b)).wrapping_mul(PRIME))
}

fn uuid_from_hash(h: u128) -> String {
    let s = format!("{h:032x}");
    format!(
        "{}-{}-{}-{}-{}",
        &s[0..8],
        &s[8..12],
        &s[12..16],
        &s[16..20],
        &s[20..32]
    )
}

fn escape(s: &str) -> String {
    s.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
        .replace('"', "&quot;")
}

fn causality(c: Causality) -> &'static str {
    match c {
        Causality::Independent => "independent",
        Causality::Input => "input",
        Causality::Parameter => "parameter",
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

fn number(x: f64) -> String {
    format!("{x:?}")
}

fn render(t: &Table, version: FmiVersion, token: &str, generated_at: Option<&str>) -> String {
    let mut x = String::new();
    let (fmi_version, token_attr) = match version {
        FmiVersion::V2 => ("2.0", "guid"),
        FmiVersion::V3 => ("3.0", "instantiationToken"),
    };
    let _ = writeln!(x, r#"<?xml version="1.0" encoding="UTF-8"?>"#);
    let _ = write!(
        x,
        r#"<fmiModelDescription fmiVersion="{fmi_version}" modelName="linkavoid" {token_attr}="{token}" description="Real-time link collision avoidance for a redundant arm: joint velocities of eq. 26 from joint positions, a task and sphere obstacles" generationTool="linkavoid-fmu {}" version="{}""#,
        env!("CARGO_PKG_VERSION"),
        env!("CARGO_PKG_VERSION"),
    );
    if let Some(date) = generated_at {
        let _ = write!(x, r#" generationDateAndTime="{date}""#);
    }
    let _ = writeln!(x, r#" variableNamingConvention="structured">"#);
    match version {
        FmiVersion::V2 => {
            let _ = writeln!(
                x,
                r#"  <CoSimulation modelIdentifier="{MODEL_IDENTIFIER}" canHandleVariableCommunicationStepSize="true" canNotUseMemoryManagementFunctions="true" canGetAndSetFMUstate="true" canSerializeFMUstate="true"/>"#
            );
        }
        FmiVersion::V3 => {
            let _ = writeln!(
                x,
                r#"  <CoSimulation modelIdentifier="{MODEL_IDENTIFIER}" canHandleVariableCommunicationStepSize="true" canGetAndSetFMUState="true" canSerializeFMUState="true" hasEventMode="false" providesIntermediateUpdate="false" mightReturnEarlyFromDoStep="false"/>"#
            );
        }
    }
    let _ = writeln!(x, "  <UnitDefinitions>");
    for (name, [kg, m, s, rad]) in UNITS {
        let mut base = String::new();
        for (attr, e) in [("kg", kg), ("m", m), ("s", s), ("rad", rad)] {
            if *e != 0 {
                let _ = write!(base, r#" {attr}="{e}""#);
            }
        }
        let _ = writeln!(
            x,
            r#"    <Unit name="{}"><BaseUnit{base}/></Unit>"#,
            escape(name)
        );
    }
    let _ = writeln!(x, "  </UnitDefinitions>");
    let _ = writeln!(x, "  <LogCategories>");
    for (name, description) in LOG_CATEGORIES {
        let _ = writeln!(
            x,
            r#"    <Category name="{name}" description="{}"/>"#,
            escape(description)
        );
    }
    let _ = writeln!(x, "  </LogCategories>");
    let _ = writeln!(
        x,
        r#"  <DefaultExperiment startTime="0.0" stopTime="1.0" stepSize="0.001"/>"#
    );
    let _ = writeln!(x, "  <ModelVariables>");
    match version {
        FmiVersion::V2 => variables_fmi2(t, &mut x),
        FmiVersion::V3 => variables_fmi3(t, &mut x),
    }
    let _ = writeln!(x, "  </ModelVariables>");
    let _ = writeln!(x, "  <ModelStructure>");
    match version {
        FmiVersion::V2 => structure_fmi2(t, &mut x),
        FmiVersion::V3 => structure_fmi3(t, &mut x),
    }
    let _ = writeln!(x, "  </ModelStructure>");
    let _ = writeln!(x, "</fmiModelDescription>");
    x
}

/// Attributes shared by both versions' variable elements.
fn common_attributes(v: &Variable, name: &str, vr: usize) -> String {
    let mut a = format!(
        r#"name="{}" valueReference="{vr}" description="{}" causality="{}" variability="{}""#,
        escape(name),
        escape(v.description),
        causality(v.causality),
        variability(v.variability)
    );
    if v.causality == Causality::Output {
        a.push_str(r#" initial="calculated""#);
    }
    a
}

/// Type attributes (unit, bounds, start) of one element; `fmi3` spells booleans the same but
/// strings differently, which the callers handle.
fn type_attributes(v: &Variable) -> String {
    let mut a = String::new();
    if let Some(unit) = v.unit {
        let _ = write!(a, r#" unit="{unit}""#);
    }
    let bound = |x: f64| match v.kind {
        Kind::Int => format!("{}", x as i64),
        _ => number(x),
    };
    if let Some(min) = v.min {
        let _ = write!(a, r#" min="{}""#, bound(min));
    }
    if let Some(max) = v.max {
        let _ = write!(a, r#" max="{}""#, bound(max));
    }
    match &v.start {
        Start::None | Start::Str(_) => {}
        Start::Float(s) => {
            let _ = write!(a, r#" start="{}""#, number(*s));
        }
        Start::Int(s) => {
            let _ = write!(a, r#" start="{s}""#);
        }
        Start::Bool(s) => {
            let _ = write!(a, r#" start="{s}""#);
        }
    }
    a
}

fn variables_fmi2(t: &Table, x: &mut String) {
    let mut index = 1;
    for v in &t.variables {
        let element = match v.kind {
            Kind::Float => "Real",
            Kind::Int => "Integer",
            Kind::Bool => "Boolean",
            Kind::Str => "String",
        };
        for k in 0..v.len() {
            let _ = write!(
                x,
                r#"    <!-- index {index} --><ScalarVariable {}>"#,
                common_attributes(v, &v.element_name(k), v.offset + k)
            );
            let attrs = match &v.start {
                Start::Str(s) => format!(r#" start="{}""#, escape(s)),
                _ => type_attributes(v),
            };
            let _ = writeln!(x, "<{element}{attrs}/></ScalarVariable>");
            index += 1;
        }
    }
}

fn variables_fmi3(t: &Table, x: &mut String) {
    for v in &t.variables {
        let element = match v.kind {
            Kind::Float => "Float64",
            Kind::Int => "Int32",
            Kind::Bool => "Boolean",
            Kind::Str => "String",
        };
        let attrs = format!(
            "{}{}",
            common_attributes(v, v.name, v.fmi3_vr() as usize),
            type_attributes(v)
        );
        let mut children = String::new();
        for d in &v.dims {
            let _ = write!(children, r#"<Dimension start="{d}"/>"#);
        }
        if let Start::Str(s) = &v.start {
            let _ = write!(children, r#"<Start value="{}"/>"#, escape(s));
        }
        if children.is_empty() {
            let _ = writeln!(x, "    <{element} {attrs}/>");
        } else {
            let _ = writeln!(x, "    <{element} {attrs}>{children}</{element}>");
        }
    }
}

/// 1-based index of each FMI 2 scalar of `v` in ModelVariables.
fn fmi2_indices(t: &Table, v: &Variable) -> std::ops::Range<usize> {
    let before: usize = t.variables[..v.var as usize]
        .iter()
        .map(Variable::len)
        .sum();
    before + 1..before + 1 + v.len()
}

fn outputs(t: &Table) -> impl Iterator<Item = &Variable> {
    t.variables
        .iter()
        .filter(|v| v.causality == Causality::Output)
}

fn join<I: IntoIterator<Item = usize>>(items: I) -> String {
    items
        .into_iter()
        .map(|i| i.to_string())
        .collect::<Vec<_>>()
        .join(" ")
}

// Outputs at a communication point come from the inputs of the previous one (doStep computes
// them; Get does not): no direct feedthrough, hence `dependencies=""`. At initialization they
// are computed from the current knowns, which InitialUnknowns lists.
fn structure_fmi2(t: &Table, x: &mut String) {
    let _ = writeln!(x, "    <Outputs>");
    for v in outputs(t) {
        for i in fmi2_indices(t, v) {
            let _ = writeln!(x, r#"      <Unknown index="{i}" dependencies=""/>"#);
        }
    }
    let _ = writeln!(x, "    </Outputs>");
    let _ = writeln!(x, "    <InitialUnknowns>");
    for v in outputs(t) {
        let deps = join(
            dependency_vars(t, v)
                .into_iter()
                .flat_map(|d| fmi2_indices(t, d)),
        );
        for i in fmi2_indices(t, v) {
            let _ = writeln!(x, r#"      <Unknown index="{i}" dependencies="{deps}"/>"#);
        }
    }
    let _ = writeln!(x, "    </InitialUnknowns>");
}

fn structure_fmi3(t: &Table, x: &mut String) {
    for v in outputs(t) {
        let _ = writeln!(
            x,
            r#"    <Output valueReference="{}" dependencies=""/>"#,
            v.fmi3_vr()
        );
    }
    for v in outputs(t) {
        let deps = join(
            dependency_vars(t, v)
                .into_iter()
                .map(|d| d.fmi3_vr() as usize),
        );
        let _ = writeln!(
            x,
            r#"    <InitialUnknown valueReference="{}" dependencies="{deps}"/>"#,
            v.fmi3_vr()
        );
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn token_is_stable_and_differs_between_versions() {
        assert_eq!(token(FmiVersion::V2), token(FmiVersion::V2));
        assert_ne!(token(FmiVersion::V2), token(FmiVersion::V3));
        assert_eq!(token(FmiVersion::V2).len(), 36);
    }

    #[test]
    fn every_fmi2_scalar_appears_once() {
        let xml = model_description(FmiVersion::V2, None);
        let n: usize = table().variables.iter().map(Variable::len).sum();
        assert_eq!(xml.matches("<ScalarVariable ").count(), n);
        assert!(xml.contains(r#"name="obstacle[16].center[3]""#));
    }
}
