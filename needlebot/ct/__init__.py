"""CT-guided targeting: a synthetic CT of the robot's fiducials on a soft-tissue phantom, DICOM
series I/O, fiducial localisation and matching, rigid registration with Fitzpatrick's TRE, a
confirmation scan of the needle, and the ``ct target`` workflow (see docs/ct.md).

Conventions (SPEC §8): image points are DICOM patient coordinates (LPS, mm); robot points are
in the robot (world) frame; ``robot_to_lps_mm`` is a 4 x 4 matrix mapping robot mm to LPS mm.
"""
