//! The core's answer for given inputs, independent of the FMU's C interface: a test oracle.
//!
//! Reads a JSON array of step inputs on stdin and prints a JSON array of outputs, one per
//! input, floats printed exactly (shortest round-trip form), so that a comparison with the
//! FMU's outputs can be bit for bit.
//!
//! ```json
//! [{"q": [0,0,0,0,0,0,0],
//!   "task": {"velocity": [0.1, 0, 0]},            // or {"goal": [0.4, 0, 0.6]}
//!   "obstacles": [{"center": [0.5,0,0.5], "radius": 0.05, "velocity": [0,0,0]}],
//!   // the FMU's other task modes and obstacle shapes, named as its inputs:
//!   // "task": {"task_mode": 2, "goal": [...], "goal_rotation": [...], "task_rows": [6 bools]}
//!   // "task": {"task_mode": 1, "xdot_e": [...], "omega_e": [...], "task_rows": [...]}
//!   // {"shape": 1, "center": ..., "half_extents": [...], "rotation": [...]} (2, 3: half_length)
//!   "params": {"influence_distance": 0.2, "avoid_closest_point_only": false},
//!   "robot": "urdf/iiwa14.urdf", "tip": null}]
//! ```
//! Parameters are named as the FMU's parameters; the ones left out keep the robot's defaults
//! (`Params::for_robot`, the start values of an FMU packed for that robot).
//! `robot` defaults to the workspace's `urdf/iiwa14.urdf`, `tip` (its end-effector link) to
//! the only leaf of its tree. An input the core refuses gives `{"error": "..."}`.

use std::collections::HashMap;
use std::io::Read;
use std::path::{Path, PathBuf};
use std::process::ExitCode;

use linkavoid::{Params, RobotModel, StepData, StepInput};
use linkavoid_fmu::instance::{fmu_task, load_robot, ObstacleRow};
use linkavoid_fmu::variables::{status_code, table, ParamField};
use serde_json::{json, Value};

fn floats<const N: usize>(v: &Value, what: &str) -> Result<[f64; N], String> {
    let a = v.as_array().ok_or(format!("{what}: expected an array"))?;
    if a.len() != N {
        return Err(format!("{what}: expected {N} numbers, got {}", a.len()));
    }
    let mut out = [0.0; N];
    for (o, x) in out.iter_mut().zip(a) {
        *o = x.as_f64().ok_or(format!("{what}: not a number"))?;
    }
    Ok(out)
}

fn params(v: Option<&Value>, model: &RobotModel) -> Result<Params, String> {
    let mut p = Params::for_robot(model);
    let Some(map) = v.and_then(Value::as_object) else {
        return Ok(p);
    };
    for (name, value) in map {
        let field = table()
            .variables
            .iter()
            .find(|t| t.name == name)
            .and_then(|t| t.param)
            .ok_or(format!("params: unknown parameter {name}"))?;
        match field {
            ParamField::Float(field) => {
                *field(&mut p) = value
                    .as_f64()
                    .ok_or(format!("params.{name}: not a number"))?;
            }
            ParamField::Bool { set, .. } => {
                set(
                    &mut p,
                    value
                        .as_bool()
                        .ok_or(format!("params.{name}: not a boolean"))?,
                );
            }
        }
    }
    Ok(p)
}

/// Robot models by (file, tip link).
type Models = HashMap<(PathBuf, Option<String>), RobotModel>;

fn one(input: &Value, models: &mut Models) -> Result<Value, String> {
    let robot = input
        .get("robot")
        .and_then(Value::as_str)
        .map(PathBuf::from)
        .unwrap_or_else(|| Path::new(env!("CARGO_MANIFEST_DIR")).join("../urdf/iiwa14.urdf"));
    let tip = input.get("tip").and_then(Value::as_str).map(str::to_string);
    let key = (robot, tip);
    if !models.contains_key(&key) {
        let m = load_robot(&key.0, key.1.as_deref())?;
        models.insert(key.clone(), m);
    }
    let model = &models[&key];
    let q: Vec<f64> = input
        .get("q")
        .and_then(Value::as_array)
        .ok_or("q: expected an array")?
        .iter()
        .map(|x| x.as_f64().ok_or("q: not a number".to_string()))
        .collect::<Result<_, _>>()?;
    let task_v = input.get("task").ok_or("task: missing")?;
    let three = |name: &str, aliases: &[&str]| -> Result<[f64; 3], String> {
        match std::iter::once(name)
            .chain(aliases.iter().copied())
            .find_map(|n| task_v.get(n))
        {
            Some(v) => floats::<3>(v, &format!("task.{name}")),
            None => Ok([0.0; 3]),
        }
    };
    let mode = task_v.get("task_mode").and_then(Value::as_i64).unwrap_or(0);
    let rows = match task_v.get("task_rows") {
        Some(Value::Array(a)) if a.len() == 6 => {
            let mut mask = [true; 6];
            for (m, x) in mask.iter_mut().zip(a) {
                *m = x.as_bool().ok_or("task.task_rows: not a boolean")?;
            }
            mask
        }
        Some(_) => return Err("task.task_rows: expected 6 booleans".into()),
        None => [true; 6],
    };
    if mode == 0 && task_v.get("goal").is_none() && task_v.get("velocity").is_none() {
        return Err("task: velocity or goal".into());
    }
    let task = fmu_task(
        i32::try_from(mode).map_err(|_| "task.task_mode: out of range")?,
        task_v.get("goal").is_some() && mode == 0,
        three("xdot_e", &["velocity"])?,
        three("omega_e", &[])?,
        three("goal", &[])?,
        three("goal_rotation", &[])?,
        rows,
    );
    let obstacles = input
        .get("obstacles")
        .and_then(Value::as_array)
        .map(|a| {
            a.iter()
                .map(|o| {
                    let c = floats::<3>(o.get("center").unwrap_or(&Value::Null), "center")?;
                    let r = o
                        .get("radius")
                        .and_then(Value::as_f64)
                        .ok_or("radius: not a number")?;
                    let optional = |name: &str, default: [f64; 3]| match o.get(name) {
                        Some(w) => floats::<3>(w, name),
                        None => Ok(default),
                    };
                    let row = ObstacleRow {
                        shape: o.get("shape").and_then(Value::as_i64).unwrap_or(0) as i32,
                        center: c,
                        radius: r,
                        half_extents: optional("half_extents", [0.05; 3])?,
                        half_length: o.get("half_length").and_then(Value::as_f64).unwrap_or(0.05),
                        rotation: optional("rotation", [0.0; 3])?,
                        velocity: optional("velocity", [0.0; 3])?,
                    };
                    Ok(row.obstacle())
                })
                .collect::<Result<Vec<_>, String>>()
        })
        .transpose()?
        .unwrap_or_default();
    let params = params(input.get("params"), model)?;
    let mut data = StepData::new(model);
    let step_input = StepInput {
        q: &q,
        obstacles: &obstacles,
        task,
        params: &params,
        base_pose: None,
        joint_velocity_limits: &[],
    };
    Ok(match linkavoid::step(model, &mut data, &step_input) {
        Ok(out) => json!({
            "qdot": out.qdot,
            "status": status_code(out.status),
            "min_distance": out.min_distance.map_or(params.influence_distance, |p| p.distance),
            "n_active_points": out.active_points.len(),
            "task_residual": out.task_residual,
            "velocity_scale": out.velocity_scale,
        }),
        Err(e) => json!({ "error": e.to_string() }),
    })
}

fn run() -> Result<(), String> {
    let mut text = String::new();
    std::io::stdin()
        .read_to_string(&mut text)
        .map_err(|e| format!("stdin: {e}"))?;
    let inputs: Value = serde_json::from_str(&text).map_err(|e| format!("stdin: {e}"))?;
    let inputs = inputs
        .as_array()
        .ok_or("stdin: expected a JSON array of inputs")?;
    let mut models = HashMap::new();
    let outputs = inputs
        .iter()
        .enumerate()
        .map(|(i, input)| one(input, &mut models).map_err(|e| format!("input {i}: {e}")))
        .collect::<Result<Vec<_>, _>>()?;
    println!("{}", Value::Array(outputs));
    Ok(())
}

fn main() -> ExitCode {
    match run() {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("linkavoid-step-json: {e}");
            ExitCode::FAILURE
        }
    }
}
