//! Bad input to `step`: every rejection is a typed error naming the field the way the service
//! and the FMU show it, and nothing panics.

mod step_support;

use linkavoid::{step, Error, Obstacle, ObstacleShape, Params, StepData, StepInput, Task};
use nalgebra::{Point3, Vector3};

fn field_of(result: linkavoid::Result<linkavoid::StepOutput>) -> String {
    match result {
        Ok(out) => panic!("accepted bad input: {out:?}"),
        Err(e) => e
            .field()
            .unwrap_or_else(|| panic!("error without a field: {e}"))
            .to_string(),
    }
}

fn run(q: &[f64], obstacles: &[Obstacle], task: Task, params: &Params) -> String {
    let model = step_support::iiwa();
    let mut data = StepData::new(&model);
    field_of(step(
        &model,
        &mut data,
        &StepInput {
            q,
            obstacles,
            task,
            params,
        },
    ))
}

fn goal() -> Task {
    Task::Goal(Point3::new(0.5, 0.0, 0.5))
}

#[test]
fn wrong_joint_count_names_q() {
    let model = step_support::iiwa();
    let mut data = StepData::new(&model);
    let params = Params::default();
    let input = StepInput {
        q: &[0.0; 6],
        obstacles: &[],
        task: goal(),
        params: &params,
    };
    match step(&model, &mut data, &input) {
        Err(Error::WrongLength {
            field,
            expected,
            got,
        }) => {
            assert_eq!((field.to_string().as_str(), expected, got), ("q", 7, 6));
        }
        other => panic!("expected WrongLength, got {other:?}"),
    }
}

#[test]
fn non_finite_joint_names_its_index() {
    let mut q = step_support::HOME;
    q[3] = f64::NAN;
    assert_eq!(run(&q, &[], goal(), &Params::default()), "q[3]");
    q[3] = f64::INFINITY;
    assert_eq!(run(&q, &[], goal(), &Params::default()), "q[3]");
}

#[test]
fn non_finite_task_names_the_task() {
    let q = step_support::HOME;
    let p = Params::default();
    let v = Task::Velocity(Vector3::new(0.0, f64::NAN, 0.0));
    assert_eq!(run(&q, &[], v, &p), "task.velocity");
    let g = Task::Goal(Point3::new(f64::INFINITY, 0.0, 0.0));
    assert_eq!(run(&q, &[], g, &p), "task.goal");
}

#[test]
fn bad_obstacles_name_their_index_and_field() {
    let q = step_support::HOME;
    let p = Params::default();
    let good = Obstacle::sphere(Point3::new(1.0, 1.0, 1.0), 0.1);
    let negative = Obstacle::sphere(Point3::new(1.0, 1.0, 1.0), -0.1);
    assert_eq!(
        run(&q, &[good.clone(), negative], goal(), &p),
        "obstacles[1].sphere.radius"
    );
    let mut moving = good.clone();
    moving.velocity = Vector3::new(0.0, 0.0, f64::NAN);
    assert_eq!(run(&q, &[moving], goal(), &p), "obstacles[0].velocity[2]");
    let mut far = good.clone();
    far.pose.translation.vector.x = f64::NEG_INFINITY;
    assert_eq!(run(&q, &[far], goal(), &p), "obstacles[0].pose.position[0]");
    let flat_box = Obstacle {
        shape: ObstacleShape::Box {
            half_extents: Vector3::new(0.1, 0.0, 0.1),
        },
        ..good
    };
    assert_eq!(
        run(&q, &[flat_box], goal(), &p),
        "obstacles[0].box.half_extents.y"
    );
}

#[test]
fn every_bad_parameter_is_named() {
    let q = step_support::HOME;
    let d = Params::default();
    let cases: Vec<(Params, &str)> = vec![
        (
            Params {
                influence_distance: 0.0,
                ..d
            },
            "params.influence_distance",
        ),
        (
            Params {
                influence_distance: f64::NAN,
                ..d
            },
            "params.influence_distance",
        ),
        (
            Params {
                link_gain: -1.0,
                ..d
            },
            "params.link_gain",
        ),
        (
            Params {
                link_rate: -0.5,
                ..d
            },
            "params.link_rate",
        ),
        (
            Params {
                max_repulsion_speed: 0.0,
                ..d
            },
            "params.max_repulsion_speed",
        ),
        (
            Params {
                critical_distance: -0.01,
                ..d
            },
            "params.critical_distance",
        ),
        (
            Params {
                critical_distance: 0.2,
                ..d
            },
            "params.critical_distance",
        ),
        (
            Params {
                critical_distance: 0.3,
                ..d
            },
            "params.critical_distance",
        ),
        (
            Params {
                attractive_gain: -2.0,
                ..d
            },
            "params.attractive_gain",
        ),
        (
            Params {
                attractive_gain: f64::INFINITY,
                ..d
            },
            "params.attractive_gain",
        ),
        (
            Params {
                end_effector_repulsive_gain: -1e-4,
                ..d
            },
            "params.end_effector_repulsive_gain",
        ),
        (
            Params {
                max_end_effector_speed: -0.3,
                ..d
            },
            "params.max_end_effector_speed",
        ),
        (
            Params {
                max_damping: 0.0,
                ..d
            },
            "params.damping",
        ),
        (
            Params {
                singular_value_threshold: -1.0,
                ..d
            },
            "params.singular_value_threshold",
        ),
        (
            Params {
                velocity_limit_fraction: 0.0,
                ..d
            },
            "params.velocity_limit_fraction",
        ),
        (
            Params {
                velocity_limit_fraction: 1.5,
                ..d
            },
            "params.velocity_limit_fraction",
        ),
        (
            Params {
                position_limit_margin: f64::NAN,
                ..d
            },
            "params.position_limit_margin",
        ),
    ];
    for (params, field) in cases {
        assert_eq!(run(&q, &[], goal(), &params), field, "{params:?}");
        assert_eq!(params.validate().unwrap_err().field().unwrap(), field);
    }
    assert!(d.validate().is_ok());
}

#[test]
fn parameters_are_checked_before_the_rest() {
    // Several fields are bad at once: the order of docs/step.md, section 1, decides.
    let q = [f64::NAN; 7];
    let bad = Params {
        max_damping: -1.0,
        ..Params::default()
    };
    assert_eq!(run(&q, &[], goal(), &bad), "params.damping");
    let v = Task::Velocity(Vector3::new(f64::NAN, 0.0, 0.0));
    assert_eq!(run(&q, &[], v, &Params::default()), "q[0]");
}

#[test]
fn messages_say_why() {
    let bad = Params {
        critical_distance: 0.25,
        ..Params::default()
    };
    let message = bad.validate().unwrap_err().to_string();
    assert!(message.contains("params.critical_distance"), "{message}");
    assert!(message.contains("influence_distance"), "{message}");
}
