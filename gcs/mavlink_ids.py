"""The MAVLink ids the GCS and the simulator speak, named once.

Every number is pymavlink's, from its ``common.xml`` dialect (the constants ``mavutil.mavlink``
re-exports; ``common`` is imported directly so that no ``MAVLINK_DIALECT`` setting can change
them). The mission writer (:mod:`gcs.mission_items`), the plan importer (:mod:`gcs.import_plan`),
the exporter (:mod:`gcs.export`) and the simulated vehicle (:mod:`gcs.sim`) all read them here,
so a frame or command is never a bare number in the code.
"""

from __future__ import annotations

from pymavlink.dialects.v20 import common as mavlink

# --- frames (MAV_FRAME) --------------------------------------------------------------------
FRAME_GLOBAL = mavlink.MAV_FRAME_GLOBAL                          # altitude AMSL
FRAME_GLOBAL_INT = mavlink.MAV_FRAME_GLOBAL_INT
FRAME_GLOBAL_RELATIVE_ALT = mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT  # altitude relative to home
FRAME_GLOBAL_RELATIVE_ALT_INT = mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT
FRAME_GLOBAL_TERRAIN_ALT = mavlink.MAV_FRAME_GLOBAL_TERRAIN_ALT    # altitude above terrain
FRAME_GLOBAL_TERRAIN_ALT_INT = mavlink.MAV_FRAME_GLOBAL_TERRAIN_ALT_INT
FRAME_MISSION = mavlink.MAV_FRAME_MISSION                        # items without a position

FRAMES_AMSL = frozenset({FRAME_GLOBAL, FRAME_GLOBAL_INT})
FRAMES_RELATIVE = frozenset({FRAME_GLOBAL_RELATIVE_ALT, FRAME_GLOBAL_RELATIVE_ALT_INT})
FRAMES_TERRAIN = frozenset({FRAME_GLOBAL_TERRAIN_ALT, FRAME_GLOBAL_TERRAIN_ALT_INT})
# Each frame's twin with integer latitude/longitude (MISSION_ITEM_INT): the same altitude
# reference, so a mission read back in the INT frames is the mission sent.
INT_FRAME_TWINS = {FRAME_GLOBAL: FRAME_GLOBAL_INT,
                   FRAME_GLOBAL_RELATIVE_ALT: FRAME_GLOBAL_RELATIVE_ALT_INT,
                   FRAME_GLOBAL_TERRAIN_ALT: FRAME_GLOBAL_TERRAIN_ALT_INT}

# --- mission types (MAV_MISSION_TYPE) and upload results (MAV_MISSION_RESULT) ---------------
MISSION_TYPE_MISSION = mavlink.MAV_MISSION_TYPE_MISSION
MISSION_TYPE_FENCE = mavlink.MAV_MISSION_TYPE_FENCE
MISSION_ACCEPTED = mavlink.MAV_MISSION_ACCEPTED
MISSION_ERROR = mavlink.MAV_MISSION_ERROR
MISSION_UNSUPPORTED = mavlink.MAV_MISSION_UNSUPPORTED
MISSION_INVALID_SEQUENCE = mavlink.MAV_MISSION_INVALID_SEQUENCE
MISSION_NO_SPACE = mavlink.MAV_MISSION_NO_SPACE
MISSION_DENIED = mavlink.MAV_MISSION_DENIED

# --- commands (MAV_CMD) -----------------------------------------------------------------------
NAV_WAYPOINT = mavlink.MAV_CMD_NAV_WAYPOINT
NAV_LOITER_UNLIM = mavlink.MAV_CMD_NAV_LOITER_UNLIM
NAV_LOITER_TURNS = mavlink.MAV_CMD_NAV_LOITER_TURNS
NAV_LOITER_TIME = mavlink.MAV_CMD_NAV_LOITER_TIME
NAV_RETURN_TO_LAUNCH = mavlink.MAV_CMD_NAV_RETURN_TO_LAUNCH
NAV_LAND = mavlink.MAV_CMD_NAV_LAND
NAV_TAKEOFF = mavlink.MAV_CMD_NAV_TAKEOFF
DO_SET_MODE = mavlink.MAV_CMD_DO_SET_MODE
DO_SET_MISSION_CURRENT = mavlink.MAV_CMD_DO_SET_MISSION_CURRENT
DO_CHANGE_SPEED = mavlink.MAV_CMD_DO_CHANGE_SPEED
DO_SET_ROI_LOCATION = mavlink.MAV_CMD_DO_SET_ROI_LOCATION
DO_SET_ROI_WPNEXT_OFFSET = mavlink.MAV_CMD_DO_SET_ROI_WPNEXT_OFFSET
DO_SET_ROI_NONE = mavlink.MAV_CMD_DO_SET_ROI_NONE
DO_SET_ROI = mavlink.MAV_CMD_DO_SET_ROI
DO_DIGICAM_CONTROL = mavlink.MAV_CMD_DO_DIGICAM_CONTROL
DO_MOUNT_CONTROL = mavlink.MAV_CMD_DO_MOUNT_CONTROL
DO_SET_CAM_TRIGG_DIST = mavlink.MAV_CMD_DO_SET_CAM_TRIGG_DIST
DO_SET_CAM_TRIGG_INTERVAL = mavlink.MAV_CMD_DO_SET_CAM_TRIGG_INTERVAL
DO_GIMBAL_MANAGER_PITCHYAW = mavlink.MAV_CMD_DO_GIMBAL_MANAGER_PITCHYAW
DO_GIMBAL_MANAGER_CONFIGURE = mavlink.MAV_CMD_DO_GIMBAL_MANAGER_CONFIGURE
IMAGE_START_CAPTURE = mavlink.MAV_CMD_IMAGE_START_CAPTURE
IMAGE_STOP_CAPTURE = mavlink.MAV_CMD_IMAGE_STOP_CAPTURE
SET_CAMERA_MODE = mavlink.MAV_CMD_SET_CAMERA_MODE
SET_CAMERA_ZOOM = mavlink.MAV_CMD_SET_CAMERA_ZOOM
SET_CAMERA_FOCUS = mavlink.MAV_CMD_SET_CAMERA_FOCUS

# --- command results, status flags, mount and gimbal enums ---------------------------------------------------
RESULT_ACCEPTED = mavlink.MAV_RESULT_ACCEPTED
RESULT_DENIED = mavlink.MAV_RESULT_DENIED
SYS_STATUS_PREARM_CHECK = mavlink.MAV_SYS_STATUS_PREARM_CHECK
SENSOR_3D_GYRO = mavlink.MAV_SYS_STATUS_SENSOR_3D_GYRO
SENSOR_3D_ACCEL = mavlink.MAV_SYS_STATUS_SENSOR_3D_ACCEL
SENSOR_3D_MAG = mavlink.MAV_SYS_STATUS_SENSOR_3D_MAG
SENSOR_ABSOLUTE_PRESSURE = mavlink.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE
SENSOR_GPS = mavlink.MAV_SYS_STATUS_SENSOR_GPS
MOUNT_MODE_MAVLINK_TARGETING = mavlink.MAV_MOUNT_MODE_MAVLINK_TARGETING
GIMBAL_MANAGER_FLAGS_YAW_LOCK = mavlink.GIMBAL_MANAGER_FLAGS_YAW_LOCK
