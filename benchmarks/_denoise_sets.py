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
