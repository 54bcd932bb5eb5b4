"""Names of the per-point attributes a map stores beside its 3D points (docs/data-formats.md).

Observation filters and the map code refer to attributes through these names only.
"""

MAX_DISTANCE = "max_distance"  # L (Eq. 4), metres
MEAN_DIRECTION = "mean_direction"  # n (Eq. 5), unit vector from the point towards the cameras
CONE_APERTURE_DEG = "cone_aperture_deg"  # θ (Eq. 6): the cone's full opening angle
TRACK_LENGTH = "track_length"
REPROJECTION_ERROR_PX = "reprojection_error_px"  # mean over the track
SEMANTIC_LABEL = "semantic_label"  # majority vote over the track; IGNORE_LABEL if none
SEMANTIC_VOTE_SHARE = "semantic_vote_share"  # share of the track voting for the label
DESCRIPTOR_SOURCE = "descriptor_source"  # (image index, keypoint index) of the track's medoid

IGNORE_LABEL = 255  # Cityscapes' "ignore" train id
