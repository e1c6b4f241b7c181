<?xml version="1.0" encoding="UTF-8"?>
<testsuites name="sdab certify" tests="1" failures="1">
  <testsuite name="sdab-certify" tests="1" failures="1" errors="0" skipped="0">
    <testcase classname="sdab.certify" name="certificate">
      <failure message="sdab certify started at 2026-12-12T06:57:02Z and has not finished; if no run is in progress it was interrupted -- this is NOT a passing certificate" />
    </testcase>
  </testsuite>
</testsuites>
