"""Footstep courses: the example walks in the repo's examples/*.json, listed and served by name."""

from __future__ import annotations

import json
import re
from pathlib import Path

from fastapi import APIRouter, Depends, HTTPException
from pydantic import BaseModel, Field

from engine.text import quoted
from service.deps import SettingsDep
from service.models import ErrorOut

# The repo's examples/ folder (service/routers -> repo root); `STOPY_COURSES_DIR` points elsewhere,
# e.g. in a container where the package is installed without the source tree.
DEFAULT_COURSES_DIR = Path(__file__).resolve().parents[2] / "examples"
COURSE_NAME = re.compile(r"[A-Za-z0-9][A-Za-z0-9_.-]{0,99}")

router = APIRouter(prefix="/v1/courses", tags=["courses"])


class CourseSummary(BaseModel):
    name: str = Field(description="File name without `.json`; use it in `GET /v1/courses/{name}`.")
    title: str
    footstep_count: int
    fps: float | None = None
    has_terrain: bool


class CourseList(BaseModel):
    courses: list[CourseSummary]


def courses_dir(settings: SettingsDep) -> Path:
    """Folder the courses are read from (a dependency, so an app or a test can override it)."""
    return settings.courses_dir or DEFAULT_COURSES_DIR


def read_course(path: Path) -> dict:
    """A course file as a dict; ValueError naming the problem when it is not a course."""
    try:
        course = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise ValueError(f"{path.name}: not readable JSON ({exc})") from None
    if not isinstance(course, dict) or not isinstance(course.get("footsteps"), list):
        raise ValueError(f"{path.name}: a course is an object with a 'footsteps' list")
    return course


def course_summary(name: str, course: dict) -> dict:
    return {
        "name": name,
        "title": str(course.get("title") or name.replace("_", " ")),
        "footstep_count": len(course["footsteps"]),
        "fps": course.get("fps"),
        "has_terrain": bool(course.get("terrain")),
    }


@router.get("", summary="List the example footstep courses", response_model=CourseList)
def list_courses(folder: Path = Depends(courses_dir)) -> dict:
    summaries = []
    for path in sorted(folder.glob("*.json")) if folder.is_dir() else []:
        try:  # (pydantic's ValidationError is a ValueError: a summary that is not one, e.g. fps "fast")
            summaries.append(CourseSummary.model_validate(course_summary(path.stem, read_course(path))))
        except ValueError:
            continue  # not a course (e.g. another kind of example file): leave it out of the list
    return {"courses": summaries}


@router.get(
    "/{name}",
    summary="One example course: footsteps, fps and optional terrain (a walk request body)",
    responses={404: {"model": ErrorOut, "description": "No such course, or its file is not a course"}},
)
def get_course(name: str, folder: Path = Depends(courses_dir)) -> dict:
    if not COURSE_NAME.fullmatch(name) or not (folder / f"{name}.json").is_file():
        known = sorted(p.stem for p in folder.glob("*.json")) if folder.is_dir() else []
        raise HTTPException(404, f"no course named {quoted(name)}; known: {known}")
    path = folder / f"{name}.json"
    try:
        return read_course(path)
    except ValueError as exc:
        raise HTTPException(404, f"course {name!r} is not usable: {exc}") from None
