"""Synthetic orchard and greenhouse scenes rendered through a D435-like depth model into real .db3 recordings.

`generate(scenario, out)` writes the recording (colour and depth streams with their own intrinsics and the
depth-to-colour extrinsic), a ground-truth CSV from the scene geometry and a scene JSON. Every accuracy
number the project reports is measured against that truth.
"""

from fieldsize.synth.depth_model import DepthModel
from fieldsize.synth.faults import CameraFaults
from fieldsize.synth.generate import GenerateResult, generate, output_paths
from fieldsize.synth.mount import MountPose
from fieldsize.synth.scenarios import SCENARIOS
from fieldsize.synth.truth import load_truth

__all__ = ["SCENARIOS", "CameraFaults", "DepthModel", "GenerateResult", "MountPose", "generate", "load_truth",
           "output_paths"]
