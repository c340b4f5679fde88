"""The one split of ``../shared/meshes/denoise`` into a tuning set and an evaluation set.

Any search for a denoising default, stopping rule or selection may read the clean meshes of the
tuning set only; the evaluation set's clean meshes are read to score results and for nothing
else. The tuning set is the three folders the defaults were first searched on (so they could not
be evaluation rows any more). The fandisk shape recurs in the evaluation set under other noise
(gnf-fandisk0.7, tgv-fandisk, gcnd-fandisk-n6): the split is by folder, not by shape.
"""

TUNING = ("gnf-fandisk0.3", "dmp-bumpy", "gnf-twelve0.5imp")


def split_of(folder_name: str) -> str:
    return "tuning" if folder_name in TUNING else "evaluation"


#: Noisy copies (58) of clean meshes no evaluation folder holds — common shapes that are not an
#: evaluation shape, and the tuning folders' own clean meshes at other levels — for searches
#: that need more shapes than three folders (search_smooth.py): (path under ../shared/meshes,
#: noise level). Noise seed 1. The bunny, fandisk.obj, dragon and the rest of the evaluation
#: shapes are left out.
SYNTHETIC_TUNING = (
    ("common/camelhead.off", 0.3),
    ("common/camelhead.off", 0.6),
    ("common/lion.off", 0.3),
    ("common/rocker-arm.obj", 0.3),
    ("common/rocker-arm.obj", 0.6),
    ("common/cheburashka.obj", 0.5),
    ("common/fertility.off", 0.5),
    ("common/cow.obj", 0.3),
    ("denoise/gnf-fandisk0.3/clean.obj", 0.2),
    ("denoise/gnf-fandisk0.3/clean.obj", 0.6),
    ("denoise/gnf-twelve0.5imp/clean.obj", 0.8),
    # low noise on the curved shapes (seventh session: the set had none below 0.3)
    *(
        (f"common/{shape}", level)
        for shape in (
            "camelhead.off",
            "lion.off",
            "rocker-arm.obj",
            "cheburashka.obj",
            "fertility.off",
            "cow.obj",
        )
        for level in (0.1, 0.2)
    ),
)
SYNTHETIC_SEED = 1


#: The learned filter's training meshes (benchmarks/reproduction/train_denoise_default.py):
#: clean meshes under ../shared/meshes no evaluation folder holds — the tuning folders' clean
#: meshes and the common shapes of SYNTHETIC_TUNING — and built-in shapes. The bunny, fandisk.obj,
#: the dragon and the other evaluation shapes are left out.
TRAINING_MESHES = (
    "common/camelhead.off",
    "common/lion.off",
    "common/rocker-arm.obj",
    "common/cheburashka.obj",
    "common/fertility.off",
    "common/cow.obj",
    "denoise/gnf-fandisk0.3/clean.obj",
    "denoise/dmp-bumpy/clean.obj",
    "denoise/gnf-twelve0.5imp/clean.obj",
)
TRAINING_BUILTINS = ("builtin:blob", "builtin:torus", "builtin:box")
#: the tuning folder whose MAD the shipped model's record holds (the test reproduces it)
CHECK_FOLDER = "gnf-twelve0.5imp"
