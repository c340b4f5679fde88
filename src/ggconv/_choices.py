"""Option values that the CLI's parser offers and the library checks: one definition, kept free of
numpy and scipy so that building the parser (``ggconv --help``) stays a tenth of a second."""

#: edge weights of the Laplacian (ggconv.operators; docs/paper.md#normalization)
WEIGHT_KINDS = ("robust", "cotan", "cotan-clamped", "uniform")

#: the denoisers of ``ggconv denoise --method`` (ggconv.tasks.denoise)
DENOISE_METHODS = ("learned", "ggnn", "eggc-normals", "taubin", "bilateral")
#: what ``ggconv denoise-train --method`` trains (ggconv.tasks.denoise)
DENOISE_TRAIN_METHODS = ("learned", "ggnn")
