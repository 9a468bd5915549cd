//! Kortex function uids (`service_id << 16 | rpc_id`) used by the client.

pub(crate) const BASE_SERVICE_ID: u16 = 2;

pub(crate) const CREATE_SESSION: u32 = 0x10001;
pub(crate) const CLOSE_SESSION: u32 = 0x10002;
pub(crate) const KEEP_ALIVE: u32 = 0x10003;

pub(crate) const EXECUTE_WAYPOINT_TRAJECTORY: u32 = 0x200E2;
pub(crate) const VALIDATE_WAYPOINT_LIST: u32 = 0x200EB;
pub(crate) const ON_NOTIFICATION_ACTION_TOPIC: u32 = 0x2006A;
pub(crate) const STOP: u32 = 0x20070;
pub(crate) const APPLY_EMERGENCY_STOP: u32 = 0x20091;
pub(crate) const CLEAR_FAULTS: u32 = 0x20092;
pub(crate) const GET_MEASURED_JOINT_ANGLES: u32 = 0x2007E;
pub(crate) const SEND_GRIPPER_COMMAND: u32 = 0x20088;
pub(crate) const SET_SERVOING_MODE: u32 = 0x20098;
pub(crate) const CREATE_PROTECTION_ZONE: u32 = 0x20014;
pub(crate) const DELETE_PROTECTION_ZONE: u32 = 0x20017;
pub(crate) const READ_ALL_PROTECTION_ZONES: u32 = 0x20018;

pub(crate) const REFRESH_FEEDBACK: u32 = 0x30003;
