//! The defaults the proto's comments quote are the core's: every `Default X.` of a `Params` or
//! `DmpParams` field and every `the core's default (X)` of a coupling gain, read from
//! `proto/linkavoid/v1/linkavoid.proto` and compared with `Params::default()`,
//! `DmpParams::default()` and the `Coupling` constructors. (The proto once said 0.5 and 1000
//! for the coupling gains while the core used 0.1 and 3000.)

use linkavoid::dmp::{Coupling, DmpParams};
use linkavoid::Params;
use linkavoid_server::convert::params_to_proto;
use std::collections::BTreeMap;

/// `message -> field -> the number the comment above the field quotes`.
fn quoted_defaults() -> BTreeMap<(String, String), String> {
    let path = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../proto/linkavoid/v1/linkavoid.proto"
    );
    let text = std::fs::read_to_string(path).expect("the proto");
    let mut out = BTreeMap::new();
    let (mut message, mut comment) = (String::new(), String::new());
    for line in text.lines().map(str::trim) {
        if let Some(rest) = line.strip_prefix("message ") {
            message = rest.trim_end_matches(" {").to_string();
            comment.clear();
        } else if let Some(c) = line.strip_prefix("//") {
            comment.push_str(c);
            comment.push(' ');
        } else if line.contains(" = ") && line.ends_with(';') && !comment.is_empty() {
            let field = line
                .trim_start_matches("optional ")
                .split_whitespace()
                .nth(1)
                .expect("a field name")
                .to_string();
            let quoted = comment
                .split("Default ")
                .nth(1)
                .or_else(|| comment.split("the core's default (").nth(1));
            if let Some(q) = quoted {
                let value: String = q
                    .chars()
                    .take_while(|c| !matches!(c, ' ' | ';' | ')' | ','))
                    .collect();
                out.insert(
                    (message.clone(), field),
                    value.trim_end_matches('.').to_string(),
                );
            }
            comment.clear();
        } else {
            comment.clear();
        }
    }
    out
}

fn number(text: &str) -> f64 {
    match text {
        "true" => 1.0,
        "false" => 0.0,
        _ => text
            .parse()
            .unwrap_or_else(|_| panic!("'{text}' is not a number")),
    }
}

#[test]
fn the_proto_quotes_the_cores_defaults() {
    let quoted = quoted_defaults();
    // Params: every field the proto has a default for, through the server's own conversion.
    let params = params_to_proto(&Params::default());
    let core: BTreeMap<&str, f64> = [
        ("influence_distance", params.influence_distance),
        ("link_gain", params.link_gain),
        ("link_rate", params.link_rate),
        ("max_repulsion_speed", params.max_repulsion_speed),
        ("critical_distance", params.critical_distance),
        ("attractive_gain", params.attractive_gain),
        (
            "end_effector_repulsive_gain",
            params.end_effector_repulsive_gain,
        ),
        ("max_end_effector_speed", params.max_end_effector_speed),
        ("damping", params.damping),
        ("singular_value_threshold", params.singular_value_threshold),
        ("velocity_limit_fraction", params.velocity_limit_fraction),
        ("position_limit_margin", params.position_limit_margin),
        ("safety_layer", params.safety_layer.map(f64::from)),
        ("damper_gain", params.damper_gain),
        ("stopping_distance", params.stopping_distance),
    ]
    .into_iter()
    .map(|(name, value)| (name, value.expect("every default is set")))
    .collect();
    let mut compared = 0;
    for ((message, field), text) in &quoted {
        let expected = match message.as_str() {
            "Params" => core.get(field.as_str()).copied(),
            "DmpParams" => {
                let d = DmpParams::default();
                match field.as_str() {
                    "n_basis" => Some(d.n_basis as f64),
                    "alpha_z" => Some(d.alpha_z),
                    "alpha_x" => Some(d.alpha_x),
                    "min_amplitude" => Some(d.min_amplitude),
                    _ => None, // beta_z's default is a formula (alpha_z / 4)
                }
            }
            "DynamicPotential" | "SteeringAngle" => {
                let coupling = if message == "DynamicPotential" {
                    Coupling::dynamic_potential()
                } else {
                    Coupling::steering_angle()
                };
                match (coupling, field.as_str()) {
                    (Coupling::DynamicPotential { lambda, .. }, "lambda") => Some(lambda),
                    (Coupling::DynamicPotential { beta, .. }, "beta") => Some(beta),
                    (Coupling::SteeringAngle { gamma, .. }, "gamma") => Some(gamma),
                    _ => None, // the steering beta is quoted as 20 / pi
                }
            }
            _ => None,
        };
        let Some(expected) = expected else { continue };
        compared += 1;
        assert_eq!(
            number(text),
            expected,
            "{message}.{field}: the proto says {text}, the core uses {expected}"
        );
    }
    // Every Params field with a default, three DMP numbers and three coupling gains.
    assert!(
        compared >= 15 + 3 + 3,
        "only {compared} defaults compared: {quoted:?}"
    );
}
