# Every token, whatever the budget: diagnostics only, labelled "all (ignores budget)" in reports.
name: all
