"""Training the ResNet-GeM-ArcFace global descriptor (`rlocs train retrieval`).

``network`` (ResNet-GeM and its checkpoint), ``losses`` (ArcFace), ``data`` (training CSVs in
Google Landmarks v2's and a plain layout, augmentations), ``training`` (the loop, checkpoints
and resume), ``command`` (the CLI handler). See docs/retrieval.md.
"""
