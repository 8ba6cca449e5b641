//! RTDE field types and values (big-endian on the wire), and the field catalogue: the names a
//! controller knows, with their types, as UR's RTDE guide lists them.

/// A field type.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Type {
    /// uint8, 0 = false.
    Bool,
    /// uint8.
    Uint8,
    /// uint32.
    Uint32,
    /// uint64.
    Uint64,
    /// int32.
    Int32,
    /// binary64.
    Double,
    /// 3 × binary64.
    Vector3d,
    /// 6 × binary64.
    Vector6d,
    /// 6 × int32.
    Vector6Int32,
    /// 6 × uint32.
    Vector6Uint32,
}

impl Type {
    /// The name the controller sends.
    pub fn name(self) -> &'static str {
        match self {
            Type::Bool => "BOOL",
            Type::Uint8 => "UINT8",
            Type::Uint32 => "UINT32",
            Type::Uint64 => "UINT64",
            Type::Int32 => "INT32",
            Type::Double => "DOUBLE",
            Type::Vector3d => "VECTOR3D",
            Type::Vector6d => "VECTOR6D",
            Type::Vector6Int32 => "VECTOR6INT32",
            Type::Vector6Uint32 => "VECTOR6UINT32",
        }
    }

    /// A type from its name (`None` for `NOT_FOUND`, `IN_USE` and anything unknown).
    pub fn parse(s: &str) -> Option<Self> {
        Some(match s {
            "BOOL" => Type::Bool,
            "UINT8" => Type::Uint8,
            "UINT32" => Type::Uint32,
            "UINT64" => Type::Uint64,
            "INT32" => Type::Int32,
            "DOUBLE" => Type::Double,
            "VECTOR3D" => Type::Vector3d,
            "VECTOR6D" => Type::Vector6d,
            "VECTOR6INT32" => Type::Vector6Int32,
            "VECTOR6UINT32" => Type::Vector6Uint32,
            _ => return None,
        })
    }

    /// Serialized size (bytes).
    pub fn size(self) -> usize {
        match self {
            Type::Bool | Type::Uint8 => 1,
            Type::Uint32 | Type::Int32 => 4,
            Type::Uint64 | Type::Double => 8,
            Type::Vector3d => 24,
            Type::Vector6d => 48,
            Type::Vector6Int32 | Type::Vector6Uint32 => 24,
        }
    }

    /// The zero value of this type.
    pub fn zero(self) -> Value {
        match self {
            Type::Bool => Value::Bool(false),
            Type::Uint8 => Value::Uint8(0),
            Type::Uint32 => Value::Uint32(0),
            Type::Uint64 => Value::Uint64(0),
            Type::Int32 => Value::Int32(0),
            Type::Double => Value::Double(0.0),
            Type::Vector3d => Value::Vector3d([0.0; 3]),
            Type::Vector6d => Value::Vector6d([0.0; 6]),
            Type::Vector6Int32 => Value::Vector6Int32([0; 6]),
            Type::Vector6Uint32 => Value::Vector6Uint32([0; 6]),
        }
    }

    /// Decodes `b` (exactly [`Type::size`] bytes).
    pub(crate) fn decode(self, b: &[u8]) -> Value {
        let f = |i: usize| f64::from_be_bytes(b[8 * i..8 * i + 8].try_into().unwrap_or([0; 8]));
        let u = |i: usize| u32::from_be_bytes(b[4 * i..4 * i + 4].try_into().unwrap_or([0; 4]));
        match self {
            Type::Bool => Value::Bool(b[0] != 0),
            Type::Uint8 => Value::Uint8(b[0]),
            Type::Uint32 => Value::Uint32(u(0)),
            Type::Uint64 => Value::Uint64(u64::from_be_bytes(b[..8].try_into().unwrap_or([0; 8]))),
            Type::Int32 => Value::Int32(u(0) as i32),
            Type::Double => Value::Double(f(0)),
            Type::Vector3d => Value::Vector3d(std::array::from_fn(f)),
            Type::Vector6d => Value::Vector6d(std::array::from_fn(f)),
            Type::Vector6Int32 => Value::Vector6Int32(std::array::from_fn(|i| u(i) as i32)),
            Type::Vector6Uint32 => Value::Vector6Uint32(std::array::from_fn(u)),
        }
    }
}

/// A field value.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Value {
    /// BOOL.
    Bool(bool),
    /// UINT8.
    Uint8(u8),
    /// UINT32.
    Uint32(u32),
    /// UINT64.
    Uint64(u64),
    /// INT32.
    Int32(i32),
    /// DOUBLE.
    Double(f64),
    /// VECTOR3D.
    Vector3d([f64; 3]),
    /// VECTOR6D.
    Vector6d([f64; 6]),
    /// VECTOR6INT32.
    Vector6Int32([i32; 6]),
    /// VECTOR6UINT32.
    Vector6Uint32([u32; 6]),
}

impl Value {
    /// Its type.
    pub fn kind(&self) -> Type {
        match self {
            Value::Bool(_) => Type::Bool,
            Value::Uint8(_) => Type::Uint8,
            Value::Uint32(_) => Type::Uint32,
            Value::Uint64(_) => Type::Uint64,
            Value::Int32(_) => Type::Int32,
            Value::Double(_) => Type::Double,
            Value::Vector3d(_) => Type::Vector3d,
            Value::Vector6d(_) => Type::Vector6d,
            Value::Vector6Int32(_) => Type::Vector6Int32,
            Value::Vector6Uint32(_) => Type::Vector6Uint32,
        }
    }

    /// Appends the big-endian bytes.
    pub fn encode(&self, out: &mut Vec<u8>) {
        match self {
            Value::Bool(b) => out.push(u8::from(*b)),
            Value::Uint8(v) => out.push(*v),
            Value::Uint32(v) => out.extend_from_slice(&v.to_be_bytes()),
            Value::Uint64(v) => out.extend_from_slice(&v.to_be_bytes()),
            Value::Int32(v) => out.extend_from_slice(&v.to_be_bytes()),
            Value::Double(v) => out.extend_from_slice(&v.to_be_bytes()),
            Value::Vector3d(v) => v.iter().for_each(|x| out.extend_from_slice(&x.to_be_bytes())),
            Value::Vector6d(v) => v.iter().for_each(|x| out.extend_from_slice(&x.to_be_bytes())),
            Value::Vector6Int32(v) => v.iter().for_each(|x| out.extend_from_slice(&x.to_be_bytes())),
            Value::Vector6Uint32(v) => v.iter().for_each(|x| out.extend_from_slice(&x.to_be_bytes())),
        }
    }

    /// As a double, if it is one.
    pub fn as_f64(&self) -> Option<f64> {
        if let Value::Double(v) = self { Some(*v) } else { None }
    }

    /// As six doubles, if it is a VECTOR6D.
    pub fn as_vector6(&self) -> Option<[f64; 6]> {
        if let Value::Vector6d(v) = self { Some(*v) } else { None }
    }

    /// As an integer (INT32, UINT32, UINT8, BOOL, UINT64 within range).
    pub fn as_i64(&self) -> Option<i64> {
        match self {
            Value::Bool(b) => Some(i64::from(*b)),
            Value::Uint8(v) => Some(i64::from(*v)),
            Value::Uint32(v) => Some(i64::from(*v)),
            Value::Int32(v) => Some(i64::from(*v)),
            Value::Uint64(v) => i64::try_from(*v).ok(),
            _ => None,
        }
    }
}

const OUTPUTS: &[(&str, Type)] = &[
    ("timestamp", Type::Double),
    ("target_q", Type::Vector6d),
    ("target_qd", Type::Vector6d),
    ("target_qdd", Type::Vector6d),
    ("target_current", Type::Vector6d),
    ("target_moment", Type::Vector6d),
    ("actual_q", Type::Vector6d),
    ("actual_qd", Type::Vector6d),
    ("actual_current", Type::Vector6d),
    ("joint_control_output", Type::Vector6d),
    ("actual_TCP_pose", Type::Vector6d),
    ("actual_TCP_speed", Type::Vector6d),
    ("actual_TCP_force", Type::Vector6d),
    ("target_TCP_pose", Type::Vector6d),
    ("target_TCP_speed", Type::Vector6d),
    ("tcp_offset", Type::Vector6d),
    ("actual_digital_input_bits", Type::Uint64),
    ("actual_digital_output_bits", Type::Uint64),
    ("joint_temperatures", Type::Vector6d),
    ("actual_joint_voltage", Type::Vector6d),
    ("actual_execution_time", Type::Double),
    ("robot_mode", Type::Int32),
    ("joint_mode", Type::Vector6Int32),
    ("safety_mode", Type::Int32),
    ("safety_status", Type::Int32),
    ("actual_tool_accelerometer", Type::Vector3d),
    ("speed_scaling", Type::Double),
    ("target_speed_fraction", Type::Double),
    ("actual_momentum", Type::Double),
    ("actual_main_voltage", Type::Double),
    ("actual_robot_voltage", Type::Double),
    ("actual_robot_current", Type::Double),
    ("runtime_state", Type::Uint32),
    ("elbow_position", Type::Vector3d),
    ("elbow_velocity", Type::Vector3d),
    ("robot_status_bits", Type::Uint32),
    ("safety_status_bits", Type::Uint32),
    ("standard_analog_input0", Type::Double),
    ("standard_analog_input1", Type::Double),
    ("standard_analog_output0", Type::Double),
    ("standard_analog_output1", Type::Double),
    ("io_current", Type::Double),
    ("output_bit_registers0_to_31", Type::Uint32),
    ("output_bit_registers32_to_63", Type::Uint32),
    ("input_bit_registers0_to_31", Type::Uint32),
    ("input_bit_registers32_to_63", Type::Uint32),
    ("payload", Type::Double),
    ("payload_cog", Type::Vector3d),
    ("script_control_line", Type::Uint32),
    ("tool_output_voltage", Type::Int32),
    ("tool_mode", Type::Uint32),
    ("payload_inertia", Type::Vector6d),
    ("ft_raw_wrench", Type::Vector6d),
    ("actual_current_as_torque", Type::Vector6d),
    ("actual_current_window", Type::Vector6d),
    ("tool_analog_input_types", Type::Uint32),
    ("tool_analog_input0", Type::Double),
    ("tool_analog_input1", Type::Double),
    ("tool_output_current", Type::Double),
    ("tool_temperature", Type::Double),
    ("analog_io_types", Type::Uint32),
    ("euromap67_input_bits", Type::Uint32),
    ("euromap67_output_bits", Type::Uint32),
    ("euromap67_24V_voltage", Type::Double),
    ("euromap67_24V_current", Type::Double),
    ("tool_output_mode", Type::Uint8),
    ("tool_digital_output0_mode", Type::Uint8),
    ("tool_digital_output1_mode", Type::Uint8),
];

const INPUTS: &[(&str, Type)] = &[
    ("speed_slider_mask", Type::Uint32),
    ("speed_slider_fraction", Type::Double),
    ("standard_digital_output_mask", Type::Uint8),
    ("standard_digital_output", Type::Uint8),
    ("configurable_digital_output_mask", Type::Uint8),
    ("configurable_digital_output", Type::Uint8),
    ("tool_digital_output_mask", Type::Uint8),
    ("tool_digital_output", Type::Uint8),
    ("standard_analog_output_mask", Type::Uint8),
    ("standard_analog_output_type", Type::Uint8),
    ("standard_analog_output_0", Type::Double),
    ("standard_analog_output_1", Type::Double),
    ("input_bit_registers0_to_31", Type::Uint32),
    ("input_bit_registers32_to_63", Type::Uint32),
    ("external_force_torque", Type::Vector6d),
];

/// `prefix` followed by a register number 0–47 (or 64–127 for bit registers).
fn register(name: &str, prefix: &str, range: std::ops::RangeInclusive<u32>) -> bool {
    name.strip_prefix(prefix)
        .and_then(|n| n.parse::<u32>().ok().filter(|_| !n.starts_with('+')))
        .is_some_and(|n| range.contains(&n) && name.len() == prefix.len() + n.to_string().len())
}

/// The type of a controller output, `None` if the controller has no such output.
pub fn output_type(name: &str) -> Option<Type> {
    if let Some((_, t)) = OUTPUTS.iter().find(|(n, _)| *n == name) {
        return Some(*t);
    }
    if register(name, "output_int_register_", 0..=47) || register(name, "input_int_register_", 0..=47) {
        return Some(Type::Int32);
    }
    if register(name, "output_double_register_", 0..=47) || register(name, "input_double_register_", 0..=47) {
        return Some(Type::Double);
    }
    if register(name, "output_bit_register_", 64..=127) || register(name, "input_bit_register_", 64..=127) {
        return Some(Type::Bool);
    }
    None
}

/// The type of a controller input, `None` if the controller has no such input.
pub fn input_type(name: &str) -> Option<Type> {
    if let Some((_, t)) = INPUTS.iter().find(|(n, _)| *n == name) {
        return Some(*t);
    }
    if register(name, "input_int_register_", 0..=47) {
        return Some(Type::Int32);
    }
    if register(name, "input_double_register_", 0..=47) {
        return Some(Type::Double);
    }
    if register(name, "input_bit_register_", 64..=127) {
        return Some(Type::Bool);
    }
    None
}
