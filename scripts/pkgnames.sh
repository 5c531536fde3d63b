#!/usr/bin/env bash
# The import names laid out as links (.pkgnames/scanqc/{registration,app}) for the tools that read sources by
# path and cannot follow pyproject's package-dir mapping: mypy (scripts/typecheck.sh) and mkdocstrings (mkdocs.yml).
set -euo pipefail
cd "$(dirname "$0")/.."
mkdir -p .pkgnames/scanqc
ln -sfn ../../registration .pkgnames/scanqc/registration
ln -sfn ../../app .pkgnames/scanqc/app
