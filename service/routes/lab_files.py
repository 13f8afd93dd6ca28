"""/lab-files/preview: what demcal reads from uploaded lab files, before anything is queued."""

from __future__ import annotations

from fastapi import APIRouter, Request
from starlette.datastructures import UploadFile

from demcal.labfiles import pressure_from_name
from service import jobs
from service.deps import TeamDep
from service.schemas import LabFilePreview
from service.uploads import (
    MAX_FILE_BYTES,
    UploadError,
    parse_curves_csv,
    split_by_pressure,
)

router = APIRouter(prefix="/lab-files", tags=["lab files"])


@router.post("/preview", response_model=list[LabFilePreview],
             summary="Read lab files (multipart, one or more 'tests' parts) and say what was read and converted")
async def preview(request: Request, team: TeamDep) -> list[LabFilePreview]:
    previews = []
    await jobs.read_body(request)
    try:
        async with request.form(max_files=50, max_fields=50) as form:
            files = [item for item in form.getlist("tests") if isinstance(item, UploadFile)]
            if not files:
                raise UploadError(("body", "tests"), "attach at least one lab file as 'tests'")
            for i, upload in enumerate(files):
                name = upload.filename or f"file {i + 1}"
                content = await upload.read(MAX_FILE_BYTES + 1)
                if len(content) > MAX_FILE_BYTES:
                    raise UploadError(("body", "tests", name), f"file larger than {MAX_FILE_BYTES // 1024 // 1024} MiB")
                lab_file = parse_curves_csv(content, name)
                tests = split_by_pressure(lab_file.columns) if "confining_pressure_mpa" in lab_file.columns else \
                    [{"confining_pressure_mpa": lab_file.metadata.get("confining_pressure_mpa", pressure_from_name(name)),
                      **lab_file.columns}]
                previews.append(LabFilePreview(file=name, conversions=lab_file.conversions,
                                               metadata=lab_file.metadata, tests=tests))
    except UploadError as error:
        raise jobs.invalid(error.location, str(error)) from None
    return previews
