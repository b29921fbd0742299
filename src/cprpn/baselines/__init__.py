"""The paper's learned baselines, rebuilt in PyTorch at CPU size and trained on cprpn's data.

Why here: Table I compares CP-RPN with learned peers; to compare fairly they must see the same
maps, the same 2-channel input and the same training budget, and plan behind the same planner
contract. ``../shared/BASELINES.md`` collects each one's published recipe; each module's
docstring says where we deviate and why.

- ``unet``  — UNet-RRT*: a U-Net predicts MPT's blocky patch mask; OMPL RRT* inside it.
- ``mpt``   — Motion Planning Transformer: per-patch anchors -> mask; MPT-RRT*, MPT-IRRT*,
  MPT-RRT*-EE (mask for 1 s, then the full map, same tree).
- ``mpnet`` — MPNet: encoder + dropout planning MLP, bidirectional neural planning with
  replanning and an optional classical fallback (``mpnet_planner``).

Shared pieces: ``anchors`` (MPT's token geometry and labels), ``checkpoint`` (one file format and
the name -> module registry), ``masked`` (mask-restricted OMPL planners), ``train`` (one training
loop for every family, ``cprpn train-baseline``).
"""
