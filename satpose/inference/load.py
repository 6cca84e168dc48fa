"""One way to load a model: a shipped model's name (:mod:`satpose.zoo`), a run folder
(``satpose train``) or an ONNX export folder (``satpose export RUN --onnx OUT``),
resolved once (:func:`resolve_model`) and loaded once (:func:`load_pipeline`) into what
``predict``, ``evaluate``, ``report`` and ``export`` need.

An export folder loads on ONNX Runtime without importing torch; a run folder or a
shipped model on PyTorch.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from pathlib import Path
from typing import TYPE_CHECKING, Literal

from satpose import zoo
from satpose.errors import SatposeError
from satpose.fileio import read_json

if TYPE_CHECKING:
    from satpose.config import TrainConfig
    from satpose.data.preprocess import HistogramMatcher
    from satpose.geometry import Camera
    from satpose.inference.pipeline import Pipeline, PipelineSettings

__all__ = ["LoadedModel", "ModelSource", "histogram_matcher", "load_pipeline", "resolve_model"]

Kind = Literal["shipped", "run", "export"]
#: The file that makes a folder a run folder (besides its networks' weights).
RUN_FILE = "config.yaml"


@dataclass(frozen=True)
class ModelSource:
    """A model resolved once: the name or path as given, its folder and its kind."""

    given: str
    folder: Path
    kind: Kind

    def _written(self, what: str, inside: Path) -> Path:
        """``inside`` for a run or export; for a shipped model (inside the installed
        package, not to be written into) ``NAME-<what>`` in the working directory."""
        return Path(f"{self.folder.name}-{what}") if self.kind == "shipped" else inside

    @property
    def eval_root(self) -> Path:
        """Where ``satpose evaluate`` writes ``<split>/`` by default: ``FOLDER/eval``,
        ``NAME-eval`` for a shipped model."""
        return self._written("eval", self.folder / "eval")

    @property
    def report_dir(self) -> Path:
        """``satpose report``'s default folder: ``FOLDER/report``, ``NAME-report`` for a
        shipped model."""
        return self._written("report", self.folder / "report")

    @property
    def calibration_dir(self) -> Path:
        """Where ``satpose calibrate`` writes ``calibration.json`` by default: the folder
        itself, ``NAME-calibration`` for a shipped model."""
        return self._written("calibration", self.folder)


def resolve_model(model: str | Path | ModelSource, *, results: bool = False) -> ModelSource:
    """``model`` as a :class:`ModelSource` (a ModelSource is returned as it is).

    An existing path wins over a shipped model's name. A folder with
    ``satpose_export.json`` is an export, one with ``config.yaml`` a run; ``results``
    also takes any other folder as a run (one holding ``eval/`` results alone, for a
    report). Anything else is a one-line SatposeError naming it."""
    from satpose.inference.onnx_backend import EXPORT_FILE, is_export

    if isinstance(model, ModelSource):
        return model
    folder = zoo.resolve_run(model)
    if zoo.is_shipped(folder):
        return ModelSource(str(model), folder, "shipped")
    if is_export(folder):
        return ModelSource(str(model), folder, "export")
    if (folder / RUN_FILE).is_file() or (results and folder.is_dir()):
        return ModelSource(str(model), folder, "run")
    raise SatposeError(
        f"{folder}: not a run folder ({RUN_FILE}), an ONNX export folder ({EXPORT_FILE}) "
        "or a shipped model's name"
    )


@dataclass
class LoadedModel:
    """What predict and evaluate need: the pipeline, the camera recorded with the model
    (at training or export time), the histogram matcher (``--hist-match``, else None),
    the run's config (None for an export) and where it all came from."""

    source: ModelSource
    pipeline: Pipeline
    camera: Camera
    matcher: HistogramMatcher | None = None
    config: TrainConfig | None = None

    @property
    def settings(self) -> PipelineSettings:
        """The pipeline's settings (input sizes, refinement, test-time augmentation)."""
        return self.pipeline.settings


def histogram_matcher(source: ModelSource) -> HistogramMatcher:
    """The histogram matcher onto the training images recorded in a run (or shipped
    model) folder, ``train_histogram.json``, or named in an export's metadata."""
    from satpose.data.preprocess import HistogramMatcher
    from satpose.inference.onnx_backend import ExportInfo

    folder = source.folder
    if source.kind == "export":
        path = ExportInfo.read(folder).histogram_file
        missing = f"{folder}: the export holds no training histogram"
    else:
        path = folder / "train_histogram.json"
        missing = f"{path}: missing (the run predates histogram records)"
    if path is None or not path.is_file():
        raise SatposeError(missing)
    try:
        return HistogramMatcher.from_dict(read_json(path))
    except (ValueError, KeyError, TypeError) as e:
        raise SatposeError(f"{path}: not a histogram record ({e})") from None


def load_pipeline(
    model: str | Path | ModelSource,
    *,
    device: str = "cpu",
    hist_match: bool = False,
    threads: int | None = None,
    tta: bool | None = None,
    calibrated: bool = True,
) -> LoadedModel:
    """Resolve ``model`` once and load it: a run folder or shipped model on PyTorch
    (on ``device``), an export folder on ONNX Runtime (``threads`` intra-op threads; no
    torch import). ``hist_match`` loads the training histogram's matcher (first, so
    that a missing one fails before the networks load); ``tta`` turns test-time
    augmentation on or off (None: as the model's settings say); ``calibrated``: the
    model folder's ``calibration.json``, where it has one, sets ``confidence`` and
    ``flagged`` (:mod:`satpose.inference.confidence`)."""
    source = resolve_model(model)
    matcher = histogram_matcher(source) if hist_match else None
    if source.kind == "export":
        from satpose.inference.onnx_backend import load_export

        pipe, info = load_export(source.folder, threads=threads)
        loaded = LoadedModel(source, pipe, info.camera, matcher)
    else:
        from satpose.inference.torch_backend import run_pipeline

        pipe, cfg, camera = run_pipeline(source.folder, device)
        loaded = LoadedModel(source, pipe, camera, matcher, cfg)
    from satpose.inference.confidence import Calibration

    calibration = Calibration.load(source.folder) if calibrated else None
    loaded.pipeline = replace(pipe, settings=pipe.settings.with_tta(tta), calibration=calibration)
    return loaded
