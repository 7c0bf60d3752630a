"""Builds the numba-ready configuration tuples of the controller and the estimator from the registry."""

import numpy as np

from flightstack.control.backstepping import ControlConfig
from flightstack.estimation.estimator import EstimatorConfig
from flightstack.params import ParamRegistry
from frames.rotations import rot_body_to_world

CONTROL_PERIOD = 0.01  # s, Ts of the thesis: every cascade, both EKFs and the guidance run at 100 Hz


def control_config(r: ParamRegistry) -> ControlConfig:
    return ControlConfig(
        pos_a1=r["BS_POS_A1"], pos_a2=r["BS_POS_A2"], att_a1=r["BS_ATT_A1"], att_a2=r["BS_ATT_A2"],
        mot_a1=r["BS_MOT_A1"], mot_a2=r["BS_MOT_A2"], mot_rate_tau=r["BS_MOT_RATE_TAU"], full_model=float(r["BS_FULL_MODEL"]),
        ref_acc_ff=float(r["BS_REF_ACC_FF"]), tilt_max=r["BS_TILT_MAX"], lift_min=r["BS_LIFT_MIN"],
        mass=r["MDL_MASS"], arm=r["MDL_ARM"], lift_b=r["MDL_LIFT_B"], drag_d=r["MDL_DRAG_D"],
        ixx=r["MDL_IXX"], iyy=r["MDL_IYY"], izz=r["MDL_IZZ"], rotor_inertia=r["MDL_IROTOR"],
        kt_xy=r["MDL_KT_XY"], kt_z=r["MDL_KT_Z"], kr_xy=r["MDL_KR_XY"], kr_z=r["MDL_KR_Z"],
        k_omega0=r["MDL_KOMEGA0"], k_omega1=r["MDL_KOMEGA1"], k_omega2=r["MDL_KOMEGA2"], k_u=r["MDL_KU"],
        volts_max=r["MOT_V_MAX"],
    )


def estimator_config(r: ParamRegistry) -> EstimatorConfig:
    return EstimatorConfig(
        dt=CONTROL_PERIOD, gyro_nsd=r["EKF1_GYR_NSD"], gyro_bias_nsd=r["EKF1_GB_NSD"], att_msd=r["EKF1_ATT_MSD"],
        acc_nsd_xy=r["EKF2_ACC_NSD_XY"], acc_nsd_z=r["EKF2_ACC_NSD_Z"], acc_bias_nsd=r["EKF2_AB_NSD"],
        vel_nsd=r["EKF2_VEL_NSD"], pos_msd=r["EKF2_POS_MSD"], lipschitz=r["RED_LIPSCHITZ"],
        pose_gate=r["EKF2_EV_GATE"], pose_gate_min=r["EKF2_EV_GATE_MIN"],
    )


def imu_mounting(r: ParamRegistry) -> tuple[np.ndarray, np.ndarray]:
    """(A_s, p_s) as the flight stack knows them."""
    mount_rot = rot_body_to_world(r["IMU_ROT_ROLL"], r["IMU_ROT_PITCH"], r["IMU_ROT_YAW"])
    return mount_rot, np.array([r["IMU_POS_X"], r["IMU_POS_Y"], r["IMU_POS_Z"]])


def estimator_initial_std(r: ParamRegistry) -> tuple[float, float, float, float, float]:
    return (r["EKF1_P0_ATT"], r["EKF1_P0_GB"], r["EKF2_P0_VEL"], r["EKF2_P0_AB"], r["EKF2_P0_POS"])
