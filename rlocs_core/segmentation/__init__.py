"""Semantic segmentation: label spaces (``labels``), metrics (``metrics``) and the
``rlocs evaluate segmentation`` command (``evaluate``). See docs/segmentation.md."""
