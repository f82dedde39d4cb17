"""`fieldsize review`: a survey run's recording in the Rerun viewer, and a summary checked against its CSVs."""

from fieldsize.review.blueprint import (
    application_id,
    review_blueprint,
    save_review_blueprint,
)
from fieldsize.review.run_dir import RunFolder, open_run
from fieldsize.review.summary import Line, ReviewSummary, format_summary, summarize
from fieldsize.review.viewer import (
    ViewerError,
    has_display,
    open_native,
    serve_web,
    viewer_binary,
)

__all__ = [
    "Line",
    "ReviewSummary",
    "RunFolder",
    "ViewerError",
    "application_id",
    "format_summary",
    "has_display",
    "open_native",
    "open_run",
    "review_blueprint",
    "save_review_blueprint",
    "serve_web",
    "summarize",
    "viewer_binary",
]
