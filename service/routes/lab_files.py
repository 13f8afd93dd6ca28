"""/lab-files/preview: what demcal reads from uploaded lab files, before anything is queued."""

from __future__ import annotations

from fastapi import APIRouter, Request

from demcal.service import jobs
from demcal.service.deps import TeamDep, rate_limit
from demcal.service.lab_parsing import UploadError
from demcal.service.schemas import LabFilePreview
from demcal.service.uploads import PRESSURE_COLUMN, read_lab_files, split_by_pressure

router = APIRouter(prefix="/lab-files", tags=["lab files"])


@router.post("/preview", response_model=list[LabFilePreview],
             summary="Read lab files (multipart: one or more 'tests' parts, optionally 'columns' and "
             "'confining_pressures_mpa') and say what was read and converted",
             dependencies=[rate_limit("submissions")])
async def preview(request: Request, team: TeamDep) -> list[LabFilePreview]:
    await jobs.read_body(request)
    try:
        async with request.form(max_files=50, max_fields=50) as form:
            parsed = await read_lab_files(form)
    except UploadError as error:
        raise jobs.invalid(error.location, str(error)) from None
    return [
        LabFilePreview(
            file=name, conversions=lab_file.conversions, metadata=lab_file.metadata, warnings=lab_file.warnings,
            tests=split_by_pressure(lab_file.columns) if PRESSURE_COLUMN in lab_file.columns else
            [{PRESSURE_COLUMN: lab_file.confining_pressure_mpa, **lab_file.columns}],
        )
        for name, lab_file in parsed
    ]
