"""The paper's segmentation network (section III-B, Table 2): BiSeNetV2 with interlaced
sparse self-attention, ASPP, deformable convolutions and an ESPCN head, each switched by a
``BiSeNetV2Config`` field. Modules: ``config``, ``blocks`` (BiSeNetV2's layers), ``context``
(the added modules), ``heads``, ``network``, ``checkpoint``, ``inference``.

Nothing is imported here: ``config`` is pydantic only, so the segmenter plugin and recipe
checks read it without importing torch; import the others from their modules.
"""
