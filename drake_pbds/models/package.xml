<?xml version="1.0"?>
<package format="2">
  <name>drake_pbds</name>
  <version>0.1.0</version>
  <description>Small world models of drake_pbds's cell scenes (package://drake_pbds/...).</description>
  <maintainer email="none@example.com">drake_pbds</maintainer>
  <license>BSD-3-Clause</license>
</package>
