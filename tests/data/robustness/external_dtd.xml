<?xml version="1.0"?>
<!DOCTYPE scene SYSTEM "http://127.0.0.1:9/evil.dtd">
<scene version="3.0.0">
  <shape type="rectangle"/>
</scene>
