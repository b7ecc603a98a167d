# Thin aliases for ./kit, which does the work (and needs no make on a fresh machine).
.PHONY: lab test setup demo clean-notebooks
lab: ; ./kit lab
test: ; ./kit test
setup: ; ./kit setup
demo: ; ./kit demo
clean-notebooks: setup ; .venv/bin/python scripts/clean_notebooks.py notebooks/*.ipynb
