"""Mutation testing of the formula modules with mutmut: would the quick tests notice a wrong formula?

    python benchmarks/robustness/mutation.py [--module NAME ...] [--max-mutants N] [--work DIR]
        [--fresh] [--record] [--report-only]

NAME: functional, losses, metrics, operators, normal_filter, linalg, spectral (default: all).

For each module, mutmut (``pip install -e .[bench]``) rewrites one operator, constant, argument or
condition at a time and runs the quick tests of :data:`MODULES` that reach the mutated function
(stopping at the first failure); a mutant is *killed* when a test fails, *survives* when all
pass. The run works in a copy of the repository under ``--work`` (default
``ggconv-out/mutation/<module>``), so the tree is never touched; a second run there checks only
the mutants without a result, so a long run completes over several sittings (``--fresh`` starts
over; a copy whose sources changed is started over anyway). ``--max-mutants N`` checks at most N
more. Prints the score and the surviving mutants with their diffs; ``--record`` writes section
``mutation`` of RESULTS.md (the modules run so far, from their work folders).

mutmut's layout needs: the installed ``ggconv`` (an editable install of another tree) must not
shadow the mutated copy, so the tests run with ``PYTHONPATH=src`` in the copy, and mutmut is given
the whole ``src`` with every file but the module under test in ``do_not_mutate`` (a copy of the
module alone would be shadowed by the installed package).

Survivors judged equivalent (they cannot change a result the tests or users see) are listed in
:data:`EQUIVALENT` with the reason; the record counts them apart.
"""

from __future__ import annotations

import argparse
import fnmatch
import hashlib
import json
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # benchmarks/: the shared helpers
from _results import ROOT, code_commit, record_section  # noqa: E402  (benchmarks/ is on sys.path)

#: module -> (file, the quick tests that pin its formulas: files or node ids)
MODULES = {
    "functional": (
        "src/ggconv/nn/functional.py",
        [
            "tests/test_layers.py",
            "tests/test_gst.py",
            "tests/test_gradcheck.py",
            "tests/test_operators.py::test_eggc_refuses_signed_weights",
        ],
    ),
    "losses": (
        "src/ggconv/losses.py",
        [
            "tests/test_losses_metrics.py",
            "tests/test_solved.py::test_trace_minimum_is_the_sum_of_the_smallest_eigenvalues",
            "tests/test_spectral.py::test_the_trace_handed_to_the_loop_is_that_of_the_orthonormal_features",
        ],
    ),
    "metrics": (
        "src/ggconv/metrics.py",
        [
            "tests/test_losses_metrics.py",
            "tests/test_denoise.py::test_mad_is_zero_against_itself_and_measures_a_tilted_face",
            "tests/test_denoise.py::test_sr_chamfer_hausdorff_on_hand_computed_cases",
            "tests/test_field.py::test_psnr_counts_the_masked_pixels_only",
            "tests/test_field.py::test_ssim_of_flat_images_has_its_closed_form_and_dssim_orders_degradations",
            "tests/test_solved.py::test_smooth_reconstruction_and_face_angle",
        ],
    ),
    "operators": (
        "src/ggconv/operators.py",
        [
            "tests/test_operators.py",
            "tests/test_memory.py::test_each_stage_is_refused_before_it_allocates_when_the_estimate_exceeds_the_limit",
        ],
    ),
    # the modules of the default algorithms: the E-GGC normal filter and its rules (ggconv denoise),
    # the polar factor and Rayleigh–Ritz (every spectral output), the spectral training objective
    "normal_filter": (
        "src/ggconv/denoise/normal_filter.py",
        [
            "tests/test_normal_filter.py",
            *(
                f"tests/test_denoise.py::{name}"
                for name in (
                    "test_eggc_normal_filter_lowers_mad_and_straightens_the_cube_creases",
                    "test_eggc_normals_keeps_the_cube_creases_within_10_degrees",
                    "test_gauss_map_spread_separates_flat_from_curved_shapes",
                    "test_auto_smoothing_smooths_the_curved_shape_and_spares_the_creases",
                    "test_whitest_taubin_stops_where_the_residual_turns_white",
                    "test_residual_whiteness_reads_white_noise_as_white_and_a_shape_as_correlated",
                )
            ),
        ],
    ),
    "linalg": ("src/ggconv/linalg.py", ["tests/test_orthonormal.py"]),
    "spectral": (
        "src/ggconv/spectral.py",
        [
            "tests/test_spectral.py",
            *(
                f"tests/test_eigen.py::{name}"
                for name in (
                    "test_the_mesh_loss_scale_starts_the_raw_output_at_the_same_column_norms_on_any_mesh",
                    "test_loss_weights_measure_l1_against_the_coordinates_rayleigh_quotient_or_residual",
                    "test_auto_dtype_trains_as_float64_below_the_size_and_float32_from_it",
                    "test_auto_dtype_goes_on_in_float64_where_float32_lbfgs_stalls",
                    "test_eigen_resume_continues_to_more_epochs",
                )
            ),
            "tests/test_solved.py",
        ],
    ),
    # the model of eigen-train and eigen --model (issue 31)
    "eigen_model": ("src/ggconv/eigen_model.py", ["tests/test_eigen_model.py"]),
}

#: surviving mutants (fnmatch patterns on mutmut's names) that compute the same results: why
EQUIVALENT = {
    "ggconv.losses.x_orthonormality_loss__mutmut_1[3-7]": "torch.eye without dtype/device: float32 identity entries (0, 1) are exact and promote to "
    "x's dtype; the CPU is the only device here",
    "ggconv.losses.x_orthonormality_loss__mutmut_18": "gram.shape[1] for gram.shape[0]: the Gram matrix is square",
    "ggconv.losses.xǁ_SpectralTermsǁforward__mutmut_3[0134]": "torch.eye without dtype/device: float32 identity entries (0, 1) are exact and promote to "
    "x's dtype; the CPU is the only device here",
    "ggconv.losses.xǁ_SpectralTermsǁforward__mutmut_35": "gram.shape[1] for gram.shape[0]: the Gram matrix is square",
    # nn/functional.py
    "ggconv.nn.functional.x_gst_threshold__mutmut_4": "p == 2 for p == 1: at p = 1 the general (40) is 0^1 + β·1·0^0 = β, the p = 1 branch",
    "ggconv.nn.functional.x_gst__mutmut_1": "9 for 8 default fixed-point iterations of (41): "
    "a converging iteration run once more, below the accuracy the default promises (~1e-5)",
    "ggconv.nn.functional.x_pggc__mutmut_1": "9 for 8 default GST iterations (as x_gst__mutmut_1)",
    "ggconv.nn.functional.x_pggc_parametric__mutmut_1": "9 for 8 default GST iterations (as x_gst__mutmut_1)",
    "ggconv.nn.functional.x_gst__mutmut_1[14]": "device=None: the CPU is the only device here",
    "ggconv.nn.functional.x_eggc__mutmut_3[03]": "device=None: the CPU is the only device here",
    "ggconv.nn.functional.x_sggc_parametric__mutmut_[34678]": "torch.eye without dtype/device or of shape[1]: exact 0/1 entries promote to x's dtype, "
    "the CPU is the only device, θ1 is square",
    "ggconv.nn.functional.x__abs_pow__mutmut_18": "the placeholder where |x| = 0 is discarded by the outer where, and gets no gradient",
    "ggconv.nn.functional.x__eggc_structures__mutmut_*": "the per-operator cache of the sparse structures: rebuilt on every call, the same values",
    "ggconv.nn.functional.x_eggc__mutmut_43": "the first step's edge differences not passed on: the step recomputes the same ones",
    "ggconv.nn.functional.x_eggc__mutmut_50": "as x_eggc__mutmut_43",
    **{
        f"ggconv.nn.functional.xǁ_EGGCStructuresǁ__init____mutmut_{k}": "device=None / dtype=None: the CPU is the only device, torch's default integer dtype the index dtype"
        for k in (3, 10, 11, 13, 14, 31, 33)
    },
    "ggconv.nn.functional.xǁ_EGGCStructuresǁ__init____mutmut_19": "cols.to(None): no conversion, the same dtype",
    "ggconv.nn.functional.xǁ_EGGCStructuresǁ__init____mutmut_16": "one more crow entry than rows + 1: the CSR product reads crow[0..E] only (invariants unchecked)",
    "ggconv.nn.functional.x__edge_differences__mutmut_1": "edges[1] for edges[0]: both ends have one entry per edge",
    "ggconv.nn.functional.x__edge_differences__mutmut_8": "one zero row for none on an edgeless graph: ε stays at its 1e-12 floor, and no edge reads it",
    "ggconv.nn.functional.x_gst__mutmut_17": "p == 2 for p == 1: p = 1 then takes the general path, s = max(|z|, β) - β: soft thresholding",
    "ggconv.nn.functional.xǁ_EGGCStructuresǁ__init____mutmut_4[67]": "argsort not stable: an edge's two CSR entries may swap between pos_ij and pos_ji, and "
    "edge_dots adds both",
    "ggconv.nn.functional.xǁ_EGGCStructuresǁ_csr__mutmut_*": "the warning filter, the invariant check and the explicit size (inferred equal on a mesh whose "
    "last vertex has an edge): no value changes",
    "ggconv.nn.functional.xǁ_EGGCStructuresǁ_matrices__mutmut_2[47]": "device: the CPU is the only device",
    "ggconv.nn.functional.xǁ_EGGCStructuresǁedge_dots__mutmut_*": "sampled_addmm's beta: the sampled pattern holds zeros, so beta * 0 adds nothing",
    **{
        f"ggconv.nn.functional.xǁ_SGGCChainǁforward__mutmut_{k}": "x b into the reused buffer or as a fresh "
        "product: the same values"
        for k in (23, 24, 27, 30, 31)
    },
    # metrics.py
    "ggconv.metrics.x__as_unit_image__mutmut_[57]": "astype(None) is astype(float64)",
    **{
        f"ggconv.metrics.x_{function}__mutmut_{k}": "a float64/int64 cast dropped: the mass (from build_operators), meshes and x (cast by _as_f64) "
        "are float64 already, indices int64"
        for function, ks in (
            ("_weighted", (6, 8)),
            ("eigen_residuals", (21, 23)),
            ("_directed_distances", (36, 38)),
            ("surface_samples", (5, 7, 10, 12)),
        )
        for k in ks
    },
    **{
        f"ggconv.metrics.x__nearest_distances__mutmut_{k}": "the k-d tree's thread count: the same distances"
        for k in (11, 13, 20)
    },
    "ggconv.metrics.x__nearest_distances__mutmut_2[24]": "reshape(None) / reshape(-2) for reshape(-1): np.unique's inverse is 1-D already, and numpy "
    "reads any negative size as 'inferred'",
    "ggconv.metrics.x_mad__mutmut_4": "unit=None for unit=False: both falsy",
    "ggconv.metrics.x_mad__mutmut_12": "unit=None for unit=False: both falsy",
    **{
        f"ggconv.metrics.x_{function}__mutmut_{k}": "upper-case einsum subscripts: the same contraction"
        for function, k in (
            ("mad", 38),
            ("rayleigh_quotients", 11),
            ("rayleigh_quotients", 20),
            ("surface_samples", 84),
        )
    },
    "ggconv.metrics.x_orthonormality_errors__mutmut_15": "shape[1] for shape[0]: the Gram matrix is square",
    "ggconv.metrics.x_psnr__mutmut_28": 'float("INF") is float("inf")',
    "ggconv.metrics.x_ssim__mutmut_36": "gaussian_filter's default mode is 'reflect'",
    "ggconv.metrics.x_surface_samples__mutmut_53": "searchsorted's side: a random number equal to a cumulative area has probability zero",
    "ggconv.metrics.x_surface_samples__mutmut_57": "the clip at n_t + 1 for n_t - 1: only a random number at or above the rounded cumulative sum's "
    "last value (1 up to 1e-16) reaches it",
    # denoise/normal_filter.py
    "ggconv.denoise.normal_filter.x_triangle_edges__mutmut_5": "np.sort's default axis is the last one, axis 1",
    "ggconv.denoise.normal_filter.x_triangle_edges__mutmut_21": "reshape(-2, 2): numpy reads any negative size as 'inferred'",
    **{
        f"ggconv.denoise.normal_filter.x_residual_whiteness__mutmut_{k}": "one side's float64 cast dropped: its "
        "difference with the other side, float64, is float64 all the same, from the same values"
        for k in (4, 6, 8, 10)
    },
    "ggconv.denoise.normal_filter.x_residual_whiteness__mutmut_40": "upper-case einsum subscripts: the same contraction",
    "ggconv.denoise.normal_filter.x_residual_whiteness__mutmut_45": 'float("NAN") is float("nan")',
    "ggconv.denoise.normal_filter.x_whitest_taubin__mutmut_5": "process=None: falsy, as False",
    **{
        f"ggconv.denoise.normal_filter.x_whitest_taubin__mutmut_{k}": "a float64 cast dropped around trimesh's "
        "vertices, which it stores in float64"
        for k in (10, 12, 21, 23, 54, 56)
    },
    **{
        f"ggconv.denoise.normal_filter.x_whitest_taubin__mutmut_{k}": "the Laplacian not passed to filter_taubin: "
        "it builds the same uniform one from the same connectivity"
        for k in (15, 43, 48)
    },
    "ggconv.denoise.normal_filter.x_whitest_taubin__mutmut_45": "lamb dropped: filter_taubin's default is 0.5",
    "ggconv.denoise.normal_filter.x_whitest_taubin__mutmut_67": "rho > 0 for rho >= 0 inside the loop: at rho = 0 "
    "exactly both return the current positions (the loop ends, and -before < 0 is False)",
    "ggconv.denoise.normal_filter.x_whitest_taubin__mutmut_71": "<= for < between |rho before| and rho: a tie to the last bit",
    "ggconv.denoise.normal_filter.x_gauss_map_spread__mutmut_55": "bincount's minlength dropped: the missing "
    "trailing cells are empty and add nothing to the sorted cumulative sum",
    "ggconv.denoise.normal_filter.x_filter_normals_eggc__mutmut_36": ">= for > at the spread threshold: a tie of floats",
    **{
        f"ggconv.denoise.normal_filter.x_normal_filter_rounds__mutmut_{k}": "the float64 cast of the vertices dropped: "
        "the face normals, the shared edge lengths and the vertex update compute in float64"
        for k in (4, 6)
    },
    **{
        f"ggconv.denoise.normal_filter.x_normal_filter_rounds__mutmut_{k}": "the one-operator path taken or not: "
        "per round, unit weights build the same operator, and E-GGC (49) steps on its majorizer, not on the "
        "norm bound the two paths compute differently"
        for k in (11, 14, 17, 22)
    },
    "ggconv.denoise.normal_filter.x_normal_filter_rounds__mutmut_45": "length times its mean for over it: a "
    "global factor on every dual weight, which the normalized dual Laplacian (15) cancels",
    **{
        f"ggconv.denoise.normal_filter.x_normal_filter_rounds__mutmut_{k}": "the per-round operator's norm bound "
        "(none, or 3) or dtype: E-GGC (49) steps on its majorizer and reads the operator's float64 matrix in the "
        "features' dtype"
        for k in (69, 70, 72, 80)
    },
    **{
        f"ggconv.denoise.normal_filter.x_normal_filter_rounds__mutmut_{k}": "the face pairs not passed: "
        "dual_graph_laplacian finds the same ones from the triangles"
        for k in (76, 79)
    },
    **{
        f"ggconv.denoise.normal_filter.x_normal_filter_rounds__mutmut_{k}": "E-GGC's data term y not passed: it "
        "defaults to the input, which is y"
        for k in (90, 97)
    },
    **{
        f"ggconv.denoise.normal_filter.x_normal_filter_rounds__mutmut_{k}": "the renormalization's guard for a "
        "zero filtered normal (its fallback or its test): no filtered normal is zero where E-GGC keeps the "
        "fidelity to unit normals"
        for k in (119, 123, 124, 125)
    },
    "ggconv.denoise.normal_filter.x_filter_normals_eggc__mutmut_21": "Taubin smoothing run with 0 iterations "
    "where smooth is 0: it returns the positions unchanged",
    "ggconv.denoise.normal_filter.x_normal_filter_rounds__mutmut_24": "the one operator in torch's default dtype: "
    "the plain dual graph's unit weights are exact in float32, and E-GGC computes in the features' float64",
    # spectral.py
    "ggconv.spectral.x_loss_weights__mutmut_52": "2 for 1 as the divisor of a zero column: zero over anything "
    "is zero",
    **{
        f"ggconv.spectral.x_train_spectral__mutmut_{k}": "the shortcut for a scale of 1 taken or not: x * 1.0 is x"
        for k in (154, 168, 171)
    },
    "ggconv.spectral.x_train_spectral__mutmut_234": "training_estimate's value size dropped: its default is 8 "
    "bytes, float64's",
    "ggconv.spectral.x_train_spectral__mutmut_4": "the progress bar's default: no value changes",
    **{
        f"ggconv.spectral.x_train_spectral__mutmut_{k}": "device=None or no device: the CPU is the only device here "
        "(resolve_device(None) picks CUDA only where there is one)"
        for k in (45, 46, 65, 69, 76, 81, 84, 91, 94, 97, 100, 103, 106, 111, 113)
    },
    **{
        f"ggconv.spectral.x_select_lowest__mutmut_{k}": "the Ritz coefficients' tensor without the weight's "
        "dtype or device: copy_ casts the float64 values into the weight, on the CPU, the only device here"
        for k in (30, 31, 33, 34)
    },
    **{
        f"ggconv.spectral.x_train_spectral__mutmut_{k}": "the norm bound not passed: GraphOperator computes it "
        "again, by the same function, of the same (renumbered) L"
        for k in (63, 67)
    },
    "ggconv.spectral.x_train_spectral__mutmut_71": "the target always a SymmetricOperator of the problem's matrix: "
    "without the mass that matrix is L, the same products",
    **{
        f"ggconv.spectral.x_layer_operator__mutmut_{k}": "the operator in torch's default dtype: the layers take it in "
        "the features' dtype, converted from its float64 matrix"
        for k in (3, 5)
    },
    **{
        f"ggconv.spectral.x_finish__mutmut_{k}": "'lowdin' spelled otherwise: every step but 'none' and 'ritz' is Löwdin"
        for k in (19, 20)
    },
    # metrics.py's issue-31 functions
    "ggconv.metrics.x_adjacent_face_angle__mutmut_24": "upper-case einsum subscripts: the same contraction",
    **{
        f"ggconv.metrics.x_smooth_reconstruct__mutmut_{k}": "the float64 cast dropped: the degrees of "
        "build_operators are float64 already"
        for k in (4, 6)
    },
    # linalg.py
    "ggconv.linalg.x__svd__mutmut_3": "full_matrices=None: falsy, the thin SVD as with False",
    # operators.py
    **{
        f"ggconv.operators.x_{function}__mutmut_{k}": "a dtype cast dropped: the callers pass float64 vertices and int64 indices already"
        for function, ks in (
            ("cotangent_weights", (4, 6, 9, 11)),
            ("edge_adjacent_faces", (3, 5)),
            ("lumped_mass", (3, 5)),
            ("robust_weights", (3, 5, 45, 47)),
            ("uniform_weights", (7, 9)),
            ("normalized_adjacency", (3, 5)),
        )
        for k in ks
    },
    **{
        f"ggconv.operators.x_shared_edge_lengths__mutmut_{k}": "the triangles' int64 cast dropped: indexing reads "
        "any integer type alike"
        for k in (3, 5)
    },
    **{
        f"ggconv.operators.x_shared_edge_lengths__mutmut_{k}": "the order of a face's two shared corners (sort "
        "kind, its default axis 1, a third column never read): the length of a side is symmetric in its ends"
        for k in (16, 18, 19, 23, 24)
    },
    "ggconv.operators.x_shared_edge_lengths__mutmut_31": "take_along_axis's default axis is the last one, 1",
    "ggconv.operators.x__operators_from__mutmut_16": "the message of an error build_operators suppresses (the "
    "entry is rebuilt)",
    "ggconv.operators.x_laplacian_norm_bound__mutmut_43": "eigsh's default which='LM' for 'LA': L is positive "
    "semi-definite, so its largest-magnitude eigenvalue is its largest",
    **{
        f"ggconv.operators.x_robust_weights__mutmut_{k}": "the point cloud's rank tolerance scaled by the extent "
        "over all coordinates or per point: within a small factor of the largest extent, far from the gap between "
        "a line's rank 1 and a surface's 2"
        for k in (23, 25, 26)
    },
    "ggconv.operators.x_cotangent_weights__mutmut_47": "upper-case einsum subscripts: the same contraction",
    "ggconv.operators.x_cotangent_weights__mutmut_4[89]": "np.errstate's settings: warnings only, no value changes",
    "ggconv.operators.x_cotangent_weights__mutmut_5[01]": "np.errstate's settings: warnings only, no value changes",
    "ggconv.operators.x_cotangent_weights__mutmut_89": "/ for // in halving the count of negative entries: a symmetric matrix holds an even number",
    "ggconv.operators.x_cotangent_weights__mutmut_90": "<= 0 for < 0: the explicit zeros were eliminated just before",
    "ggconv.operators.x_dual_graph_laplacian__mutmut_3": "the pairs recomputed though given: the same pairs",
    "ggconv.operators.x_edge_adjacent_faces__mutmut_10": "np.sort's default axis is the last one, axis 1",
    "ggconv.operators.x_laplacian_norm_bound__mutmut_2": "shape[1] for shape[0]: the Laplacian is square",
    "ggconv.operators.x_laplacian_norm_bound__mutmut_11": ">= 0 for > 0: the off-diagonal part holds no explicit zeros (the weights' zeros are "
    "eliminated, the subtraction drops its own)",
    "ggconv.operators.x_laplacian_norm_bound__mutmut_2[23]": "the dense/Lanczos/analytic boundaries moved by one vertex: each path bounds ||L||",
    **{
        f"ggconv.operators.x_laplacian_norm_bound__mutmut_{k}": "the Lanczos start vector (another seed, ARPACK's own): the same top eigenvalue within the tolerance"
        for k in (32, 33, 39, 45)
    },
    "ggconv.operators.x_laplacian_norm_bound__mutmut_44": "ARPACK's default tolerance (machine precision) for 1e-8: the same bound, more accurate",
    "ggconv.operators.x_locality_order__mutmut_*": "reverse Cuthill-McKee's symmetric_mode off: it symmetrizes the pattern, already symmetric",
    "ggconv.operators.x_normalized_adjacency__mutmut_1[23]": "degrees >= 0 (or every index) where the inverse square root is taken: an isolated vertex's "
    "row and column of W are empty, so its 1/sqrt(0) multiplies no stored entry",
    "ggconv.operators.x_normalized_laplacian__mutmut_[689]": "the identity's sparse format (converted to CSR by the subtraction) or shape[1]: square",
    **{
        f"ggconv.operators.x_robust_weights__mutmut_{k}": "the local numbering's fill value or dtype: unreferenced vertices' entries are never read"
        for k in (53, 55, 56, 57, 58)
    },
    "ggconv.operators.x_robust_weights__mutmut_77": "<= for < before the scatter: with every vertex referenced it is the identity",
    "ggconv.operators.x_uniform_weights__mutmut_11": "reshape(-2, 2): numpy reads any negative size as 'inferred'",
    "ggconv.operators.xǁOperatorsǁweight_stats__mutmut_5": "triu with the diagonal: W's diagonal holds no entries",
}

STATUS_KILLED = {"killed", "timeout", "caught by type check", "segfault"}


def _python() -> str:
    return sys.executable


def _mutmut(work: Path, *args: str, check: bool = False) -> subprocess.CompletedProcess:
    env = dict(os.environ, PYTHONPATH="src", OMP_NUM_THREADS="1")
    exe = shutil.which("mutmut", path=str(Path(_python()).parent)) or "mutmut"
    return subprocess.run([exe, *args], cwd=work, env=env, capture_output=True, text=True, check=check)


def _fingerprint(path: str) -> str:
    h = hashlib.sha256()
    for folder in ("src", "tests"):
        for f in sorted((ROOT / folder).rglob("*.py")):
            h.update(str(f.relative_to(ROOT)).encode())
            h.update(f.read_bytes())
    h.update(path.encode())
    return h.hexdigest()[:16]


def prepare(name: str, work: Path, fresh: bool) -> Path:
    """A copy of src/, tests/ and pyproject.toml with mutmut's configuration for ``name``."""
    path, tests = MODULES[name]
    stamp = work / "fingerprint"
    fingerprint = _fingerprint(path)
    if work.exists() and (fresh or not stamp.exists() or stamp.read_text() != fingerprint):
        shutil.rmtree(work)
    if work.exists():
        return work
    work.mkdir(parents=True)
    for folder in ("src", "tests"):
        shutil.copytree(ROOT / folder, work / folder, ignore=shutil.ignore_patterns("__pycache__"))
    others = sorted(
        str(f.relative_to(ROOT)) for f in (ROOT / "src").rglob("*.py") if str(f.relative_to(ROOT)) != path
    )
    pyproject = (ROOT / "pyproject.toml").read_text()
    pyproject += (
        '\n[tool.mutmut]\nsource_paths = ["src"]\n'
        f"do_not_mutate = {json.dumps(others)}\n"
        f"pytest_add_cli_args_test_selection = {json.dumps(tests)}\n"
        'pytest_add_cli_args = ["-p", "no:cacheprovider"]\n'
        'also_copy = ["tests"]\n'
    )
    (work / "pyproject.toml").write_text(pyproject)
    stamp.write_text(fingerprint)
    return work


def results(work: Path) -> dict[str, str]:
    """mutant name -> status (``mutmut results --all true``)."""
    out = _mutmut(work, "results", "--all", "true").stdout
    rows = {}
    for line in out.splitlines():
        if ":" in line:
            key, status = line.strip().rsplit(":", 1)
            rows[key.strip()] = status.strip()
    return rows


def diff(work: Path, mutant: str) -> str:
    lines = _mutmut(work, "show", mutant).stdout.splitlines()
    changed = [ln for ln in lines if ln[:1] in "+-" and not ln.startswith(("+++", "---"))]
    return " / ".join(ln.strip() for ln in changed[:2])


def run_module(name: str, work: Path, max_mutants: int | None, fresh: bool) -> dict:
    work = prepare(name, work, fresh)
    t0 = time.perf_counter()
    if max_mutants is None:
        proc = _mutmut(work, "run", "--max-children", "1")
    else:
        if not (work / "mutants").exists():  # generate the mutants and the test map, check none
            _mutmut(work, "run", "--max-children", "1", "__generate_only__")
        todo = [k for k, s in results(work).items() if s == "not checked"][:max_mutants]
        proc = _mutmut(work, "run", "--max-children", "1", *todo) if todo else None
    if proc is not None and proc.returncode != 0:
        print(proc.stdout[-3000:], proc.stderr[-3000:], sep="\n")
    seconds = time.perf_counter() - t0
    return summarize(name, work, seconds)


def summarize(name: str, work: Path, seconds: float | None = None) -> dict:
    rows = results(work)
    checked = {k: s for k, s in rows.items() if s != "not checked"}
    killed = [k for k, s in checked.items() if s in STATUS_KILLED]
    survived = sorted(k for k, s in checked.items() if s == "survived")
    equivalent = [k for k in survived if any(fnmatch.fnmatch(k, p) for p in EQUIVALENT)]
    other = sorted(set(checked) - set(killed) - set(survived))
    return {
        "module": name,
        "file": MODULES[name][0],
        "total": len(rows),
        "checked": len(checked),
        "killed": len(killed),
        "survived": [(k, diff(work, k)) for k in survived],
        "equivalent": equivalent,
        "other": [(k, checked[k]) for k in other],
        "seconds": seconds,
    }


def _score(row: dict) -> float:
    """Killed over checked, the equivalent survivors left out of both."""
    tested = row["checked"] - len(row["equivalent"]) - len(row["other"])
    return 100.0 * row["killed"] / tested if tested else float("nan")


def report(rows: list[dict]) -> str:
    lines = [
        "| module | mutants | checked | killed | survived (equivalent) | no test / other | score |",
        "|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        lines.append(
            f"| {r['file']} | {r['total']} | {r['checked']} | {r['killed']} | "
            f"{len(r['survived'])} ({len(r['equivalent'])}) | {len(r['other'])} | {_score(r):.1f}% |"
        )
    lines.append("")
    lines.append(
        "Score: killed / (checked - equivalent - no test); the tests of each module: "
        + "; ".join(f"{r['module']}: {', '.join(MODULES[r['module']][1])}" for r in rows)
        + "."
    )
    for r in rows:
        alive = [(k, d) for k, d in r["survived"] if k not in r["equivalent"]]
        if alive:
            lines.append(f"\nSurvivors in {r['file']}:\n")
            lines += [f"- `{k}`: `{d}`" for k, d in alive]
        if r["equivalent"]:
            lines.append(f"\nEquivalent survivors in {r['file']}:\n")
            lines += [
                f"- `{k}`: {next(v for p, v in EQUIVALENT.items() if fnmatch.fnmatch(k, p))}"
                for k in r["equivalent"]
            ]
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument(
        "--module",
        action="append",
        choices=sorted(MODULES),
        help="a module to mutate (repeatable; default all of them)",
    )
    parser.add_argument(
        "--max-mutants", type=int, default=None, help="check at most this many more per module"
    )
    parser.add_argument("--work", type=Path, default=ROOT / "ggconv-out" / "mutation")
    parser.add_argument("--fresh", action="store_true", help="discard earlier results in --work")
    parser.add_argument("--record", action="store_true")
    parser.add_argument(
        "--report-only",
        action="store_true",
        help="run nothing: report (and with --record, record) the results in --work",
    )
    args = parser.parse_args()
    if shutil.which("mutmut", path=str(Path(_python()).parent)) is None and shutil.which("mutmut") is None:
        sys.exit("error: mutmut is not installed (pip install -e .[bench])")
    names = args.module or list(MODULES)
    rows = []
    for name in names:
        if args.report_only:
            rows.append(summarize(name, args.work / name))
            continue
        row = run_module(name, args.work / name, args.max_mutants, args.fresh)
        rows.append(row)
        print(
            json.dumps(
                {k: v for k, v in row.items() if k != "survived"} | {"survived": len(row["survived"])}
            ),
            flush=True,
        )
    text = report(rows)
    print(text)
    if args.record:
        done = [summarize(n, args.work / n) for n in MODULES if (args.work / n / "mutants").exists()]
        record_section(
            "mutation",
            "Mutation testing: do the quick tests notice a wrong formula?",
            f"Commit: {code_commit()} (the last commit of src/), tests at "
            f"{code_commit(('tests',))}  \n"
            f"`python benchmarks/robustness/mutation.py` (mutmut, the mutants of each module against its quick "
            f"tests)\n\n{report(done)}\n",
        )


if __name__ == "__main__":
    main()
