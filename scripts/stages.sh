# Shared by the training recipes (source it): each `satpose` command run is appended
# to $log (quoted, without the work folder's path) and, with DRY set, printed instead
# of run; finished stages leave OUT/.done and are skipped when the recipe is rerun.
# The recipe sets: work, log, extra, stages, dry, and sp (the satpose command, an array).
n_stage=0

record() {  # append a satpose command to $log (a finished stage's too: the card lists all)
  local line
  line=$(printf 'satpose'; printf ' %q' "$@")
  echo "${line//$work\//}" >> "$log"
  [ -z "$dry" ] || echo "${line//$work\//}"
}

run() {  # run a satpose command, and record it
  record "$@"
  [ -n "$dry" ] || "${sp[@]}" "$@"
}

stage() {  # stage RUN ARGS...: a `satpose train` stage, skipped once finished
  local out=$1
  shift
  n_stage=$((n_stage + 1))
  if [ "$n_stage" -gt "$stages" ]; then
    echo "stopping before stage $n_stage (STAGES=$stages)"
    exit 0
  fi
  if [ -f "$out/.done" ]; then
    # shellcheck disable=SC2086
    [ -n "$dry" ] || record train "$@" --out "$out" --no-progress $extra
    echo "stage $n_stage: $out finished"
    return
  fi
  # shellcheck disable=SC2086
  run train "$@" --out "$out" --no-progress $extra
  [ -n "$dry" ] || touch "$out/.done"
}

rendered() {  # rendered DIR ARGS...: satpose render, once
  local out=$1
  shift
  if [ -f "$out/.done" ]; then
    [ -n "$dry" ] || record render "$out" "$@"
  else
    run render "$out" "$@" && { [ -n "$dry" ] || touch "$out/.done"; }
  fi
}
