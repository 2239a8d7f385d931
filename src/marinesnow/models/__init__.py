"""BVI-Mamba in pure PyTorch (Lin et al. 2024), for marine snow removal.

* :mod:`.scan` — the selective scan, one interface, back ends ``reference`` / ``chunked`` / ``mamba_ssm``;
* :mod:`.deform` — modulated deformable convolution (torchvision's when importable, else pure torch);
* :mod:`.ss2d` — the 2-D selective scan block (4-direction cross-scan);
* :mod:`.blocks` — channel cross-attention, feed-forwards, patch embedding/merging, dual up-sampling;
* :mod:`.pcd` — the EDVR front end: feature pyramid, PCD alignment, fusion, reconstruction;
* :mod:`.bvimamba` — the whole model; :mod:`.presets` — its configurations as data;
* :mod:`.checkpoint` — ``save_model`` / ``load_model`` (a model file needs no training config).
"""
