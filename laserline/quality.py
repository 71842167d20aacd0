"""Quality flags, skip reasons and the rules that decided a sample's geometry: one place for all.

A flag is raised on a sample that is written (it lands in the sample's ``quality`` JSON and
the summary's counts); a skip reason names why a frame was not written (the manifest's
``skipped`` lists). Each member's value is the string stored in the records, so the names
read the same in Python, in the JSON and in docs/records.md's list.
"""

from __future__ import annotations

from enum import Enum

__all__ = ["Flag", "SkipReason", "GravityRule", "FloorRule"]


class Flag(str, Enum):
    """Raised on a written sample (``quality["flags"]``)."""

    # gravity (geometry/gravity.py)
    GRAVITY_RECOVERED = "gravity_recovered"  # Gupta from y0 failed its checks; another start passed
    GRAVITY_UNRELIABLE = "gravity_unreliable"  # no start passed: the normals do not pin gravity down
    # floor (geometry/floor.py)
    WEAK_FLOOR = "weak_floor"  # the floor plane has little support
    FLOOR_PLANE_TOO_HIGH = "floor_plane_too_high"  # the "floor" is under 0.90 m down: a bed or table
    POINTS_BELOW_FLOOR = "points_below_floor"  # many points lie under the chosen floor plane
    NO_FLOOR_PLANE = "no_floor_plane"  # no well-supported horizontal plane below the camera
    NO_FLOOR_IN_VIEW = "no_floor_in_view"  # fell back to Gupta's 1.30 m
    NO_FLOOR_DEPTH = "no_floor_depth"  # no valid point to look for the floor in
    # input (sources/)
    DEPTH_NOT_FINITE = "depth_not_finite"  # NaN, inf or negative depth read as missing (0)
    RGB_OFFSET = "rgb_offset"  # NYU raw: colour image further off in time than --max-offset-s
    ACCEL_OFFSET = "accel_offset"  # NYU raw: accelerometer record further off in time
    ACCEL_DISAGREES = "accel_disagrees"  # NYU raw: accelerometer vs Gupta gravity over the limit
    SCAN_NAN_RANGES = "scan_nan_ranges"  # bags: the LaserScan held NaN ranges (REP 117: an error), discarded
    GRAVITY_PRIORS_DISAGREE = "gravity_priors_disagree"  # bags: TF, IMU and depth gravity over the limit apart
    LASER_DEPTH_DISAGREE = "laser_depth_disagree"  # bags: the laser's returns > 3 cm (median) off the depth's planes

    def __str__(self) -> str:
        return self.value


class SkipReason(str, Enum):
    """Why a frame was not written (``Manifest.shards[k].skipped[j].reason``)."""

    BAD_FILE = "bad_file"  # a missing, truncated or corrupt input file
    NO_VALID_DEPTH = "no_valid_depth"  # under 1 % of the pixels have depth
    NO_SCAN_RETURNS = "no_scan_returns"  # the laser plane meets nothing: no reference
    NO_OXTS = "no_oxts"  # KITTI --gravity oxts without the frame's OXTS file
    NO_BENCHMARK_GT = "no_benchmark_gt"  # KITTI --gt benchmark: no official map for the frame
    BAD_BENCHMARK_GT = "bad_benchmark_gt"  # KITTI --gt benchmark: the map is not a uint16 PNG of the image's size
    NO_PARTNER = "no_partner"  # bags: no scan (or depth, IMU) stamped within --max-dt-s of the image
    NO_TRANSFORM = "no_transform"  # bags: TF does not cover the frame's stamps (it would extrapolate)
    NO_GRAVITY = "no_gravity"  # bags: the chosen gravity source gives none (an IMU reading zero)

    def __str__(self) -> str:
        return self.value


class GravityRule(str, Enum):
    """How gravity was decided (``quality["gravity_rule"]``; "+floor_plane" may be appended)."""

    GUPTA = "gupta"
    GUPTA_RESTART = "gupta_restart"
    PRIOR_IN_WALL_PLANE = "prior_in_wall_plane"
    GUPTA_UNCHECKED = "gupta_unchecked"
    VELODYNE = "velodyne"  # KITTI: the Velodyne's -z (fixed mount)
    OXTS = "oxts"  # KITTI: the Velodyne's -z corrected by the frame's OXTS roll and pitch
    ACCELEROMETER = "accelerometer"  # NYU raw: the Kinect's accelerometer (a prior, stored beside Gupta's)
    TF_FRAME = "tf_frame"  # bags: -z of a TF frame whose +z is up (--gravity-frame)
    IMU = "imu"  # bags: the IMU's orientation, else its accelerometer

    def __str__(self) -> str:
        return self.value


FLOOR_PLANE_SUFFIX = "+floor_plane"


class FloorRule(str, Enum):
    """How the camera height was decided (``quality["floor_rule"]``)."""

    GIVEN = "given"
    DOMINANT_PLANE = "dominant_plane"
    LOWEST_POINT = "lowest_point"
    GUPTA_DEFAULT = "gupta_default"
    VELODYNE_MOUNT = "velodyne_mount"  # KITTI: the Velodyne's mounting height above the road

    def __str__(self) -> str:
        return self.value
