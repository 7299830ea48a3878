<?xml version="1.0"?>
<scene version="3.0.0" xmlns:xi="http://www.w3.org/2001/XInclude">
  <xi:include href="/etc/passwd" parse="text"/>
  <shape type="rectangle"/>
</scene>
