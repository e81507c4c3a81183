//! The RTDE variables the virtual controller serves: their types, and each output's value
//! read from the simulator; the data packages due this cycle.
use super::*;

/// The type of an output variable the controller knows, or `None`.
pub(super) fn output_type(name: &str) -> Option<FieldType> {
    use FieldType::*;
    if let Some(n) = register_index(name, "output_int_register_").or_else(|| register_index(name, "input_int_register_")) {
        return (n < 48).then_some(Int32);
    }
    if let Some(n) = register_index(name, "output_double_register_").or_else(|| register_index(name, "input_double_register_")) {
        return (n < 48).then_some(Double);
    }
    if let Some(n) = register_index(name, "output_bit_register_").or_else(|| register_index(name, "input_bit_register_")) {
        return (64..128).contains(&n).then_some(Bool);
    }
    Some(match name {
        "timestamp"
        | "actual_execution_time"
        | "speed_scaling"
        | "target_speed_fraction"
        | "actual_momentum"
        | "actual_main_voltage"
        | "actual_robot_voltage"
        | "actual_robot_current"
        | "standard_analog_input0"
        | "standard_analog_input1"
        | "standard_analog_output0"
        | "standard_analog_output1"
        | "io_current"
        | "tool_analog_input0"
        | "tool_analog_input1"
        | "tool_output_current"
        | "tool_temperature"
        | "tcp_force_scalar"
        | "payload"
        | "joint_position_deviation_ratio"
        | "collision_detection_ratio" => Double,
        "target_q"
        | "target_qd"
        | "target_qdd"
        | "target_current"
        | "target_moment"
        | "actual_q"
        | "actual_qd"
        | "actual_current"
        | "joint_control_output"
        | "actual_TCP_pose"
        | "actual_TCP_speed"
        | "actual_TCP_force"
        | "target_TCP_pose"
        | "target_TCP_speed"
        | "joint_temperatures"
        | "actual_joint_voltage"
        | "ft_raw_wrench"
        | "actual_current_window"
        | "actual_current_as_torque" => Vector6d,
        "actual_tool_accelerometer" | "elbow_position" | "elbow_velocity" | "payload_cog" | "payload_inertia" => Vector3d,
        "actual_digital_input_bits" | "actual_digital_output_bits" => Uint64,
        "robot_mode" | "safety_mode" | "safety_status" | "tool_output_voltage" => Int32,
        "joint_mode" => Vector6Int32,
        "runtime_state"
        | "robot_status_bits"
        | "safety_status_bits"
        | "analog_io_types"
        | "tool_mode"
        | "tool_analog_input_types"
        | "output_bit_registers0_to_31"
        | "output_bit_registers32_to_63"
        | "input_bit_registers0_to_31"
        | "input_bit_registers32_to_63"
        | "script_control_line" => Uint32,
        "tool_output_mode" | "tool_digital_output0_mode" | "tool_digital_output1_mode" => Uint8,
        _ => return None,
    })
}

/// The type of an input variable the controller accepts, or `None`.
pub(super) fn input_type(name: &str) -> Option<FieldType> {
    use FieldType::*;
    if let Some(n) = register_index(name, "input_int_register_") {
        return (n < 48).then_some(Int32);
    }
    if let Some(n) = register_index(name, "input_double_register_") {
        return (n < 48).then_some(Double);
    }
    if let Some(n) = register_index(name, "input_bit_register_") {
        return (64..128).contains(&n).then_some(Bool);
    }
    Some(match name {
        "speed_slider_mask" | "input_bit_registers0_to_31" | "input_bit_registers32_to_63" => Uint32,
        "speed_slider_fraction" | "standard_analog_output_0" | "standard_analog_output_1" => Double,
        "standard_digital_output_mask"
        | "standard_digital_output"
        | "configurable_digital_output_mask"
        | "configurable_digital_output"
        | "tool_digital_output_mask"
        | "tool_digital_output"
        | "standard_analog_output_mask"
        | "standard_analog_output_type" => Uint8,
        "external_force_torque" => Vector6d,
        _ => return None,
    })
}

pub(super) fn register_index(name: &str, prefix: &str) -> Option<usize> {
    let digits = name.strip_prefix(prefix)?;
    if digits.is_empty() || digits.len() > 3 || !digits.bytes().all(|b| b.is_ascii_digit()) {
        return None;
    }
    digits.parse().ok()
}

pub(super) fn rotation_vector(rot: &nalgebra::UnitQuaternion<f64>) -> [f64; 3] {
    let v = rot.scaled_axis();
    [v.x, v.y, v.z]
}

pub(super) fn output_value(sim: &Sim, name: &str, t: FieldType, control_hz: f64) -> Value {
    let w = &sim.world;
    let q = w.arm().joints;
    let dt = 1.0 / CONTROL_HZ;
    let six = |v: [f64; 6]| Value::Vector6d(v);
    let pose6 = |q: &Joints| {
        let p = tcp_pose(&w.arm().kin, TOOL_LENGTH, q);
        let r = rotation_vector(&p.rot);
        [p.pos.x, p.pos.y, p.pos.z, r[0], r[1], r[2]]
    };
    let stopped = sim.program.state.stopped();
    match name {
        "timestamp" => Value::Double(sim.cycle as f64 / control_hz),
        "actual_q" => six(q),
        "target_q" => six(sim.program.target),
        "actual_qd" | "target_qd" => six(core::array::from_fn(|j| (q[j] - sim.prev_q[j]) / dt)),
        "actual_TCP_pose" => six(pose6(&q)),
        "target_TCP_pose" => six(pose6(&sim.program.target)),
        "robot_mode" => Value::Int32(robot_mode::RUNNING),
        "safety_mode" | "safety_status" => {
            Value::Int32(if sim.program.state == ProgramState::ProtectiveStop { safety_mode::PROTECTIVE_STOP } else { safety_mode::NORMAL })
        }
        "runtime_state" => Value::Uint32(if stopped { runtime_state::STOPPED } else { runtime_state::PLAYING }),
        "speed_scaling" | "target_speed_fraction" => Value::Double(1.0),
        "joint_mode" => Value::Vector6Int32([253; 6]), // JOINT_RUNNING_MODE
        "robot_status_bits" => Value::Uint32(0b11),    // power on, program running
        "safety_status_bits" => Value::Uint32(if sim.program.state == ProgramState::ProtectiveStop { 0b101 } else { 0b1 }),
        registers::PROGRAM_STATE => Value::Int32(sim.program.state as i32),
        registers::GRIPPER_WIDTH => Value::Double(w.gripper().width as f64),
        _ => {
            if let Some(n) = register_index(name, "input_int_register_") {
                return Value::Int32(sim.regs.ints[n]);
            }
            if let Some(n) = register_index(name, "input_double_register_") {
                return Value::Double(sim.regs.doubles[n]);
            }
            Value::zero(t)
        }
    }
}

pub(super) fn outputs_due(shared: &Shared, sim: &Sim) -> Vec<(Arc<Session>, Vec<u8>)> {
    let sessions = lock(&shared.sessions).clone();
    let mut out = Vec::new();
    for s in sessions {
        let st = lock(&s.state);
        let Some((recipe, every)) = st.outputs.as_ref().filter(|_| st.running) else { continue };
        if !(sim.cycle - 1).is_multiple_of(*every) {
            continue;
        }
        let values: Vec<Value> =
            recipe.names.iter().zip(&recipe.types).map(|(n, t)| output_value(sim, n, *t, shared.cfg.control_hz)).collect();
        if let Ok(Ok(bytes)) = recipe.pack(&values).map(|d| ServerMessage::Data(d).encode()) {
            drop(st);
            out.push((s, bytes));
        }
    }
    out
}

// ---------------------------------------------------------------------------------------
// RTDE connections.
